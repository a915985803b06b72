//! Linear assignment: an exact Kuhn-Munkres (Hungarian, shortest augmenting path with
//! potentials, O(n^2 m)) on rectangular cost matrices, and the greedy matcher AB3DMOT and
//! CenterPoint use. Both trackers and the evaluation share these.

/// A row-major cost matrix of `rows x cols` finite costs.
#[derive(Debug, Clone, PartialEq)]
pub struct CostMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

impl CostMatrix {
    /// A `rows x cols` matrix with every entry set to `fill`.
    pub fn new(rows: usize, cols: usize, fill: f64) -> Self {
        Self {
            rows,
            cols,
            data: vec![fill; rows * cols],
        }
    }

    /// Builds the matrix from a function of (row, col).
    pub fn from_fn(rows: usize, cols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Self {
        let mut data = Vec::with_capacity(rows * cols);
        for r in 0..rows {
            for c in 0..cols {
                data.push(f(r, c));
            }
        }
        Self { rows, cols, data }
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The entry at (row, col); `None` outside the matrix.
    pub fn get(&self, row: usize, col: usize) -> Option<f64> {
        if row < self.rows && col < self.cols {
            self.data.get(row * self.cols + col).copied()
        } else {
            None
        }
    }

    /// Sets the entry at (row, col); ignored outside the matrix.
    pub fn set(&mut self, row: usize, col: usize, value: f64) {
        if row < self.rows && col < self.cols {
            if let Some(v) = self.data.get_mut(row * self.cols + col) {
                *v = value;
            }
        }
    }

    fn at(&self, row: usize, col: usize) -> f64 {
        self.get(row, col).unwrap_or(f64::INFINITY)
    }
}

/// Minimum-cost assignment of `min(rows, cols)` pairs; returns `(row, col)` pairs sorted by row.
///
/// Costs must be finite (use [`hungarian_gated`] to forbid pairs). Exact: the classic
/// shortest-augmenting-path Kuhn-Munkres with row/column potentials, O(n^2 m) for n <= m.
pub fn hungarian(cost: &CostMatrix) -> Vec<(usize, usize)> {
    if cost.rows == 0 || cost.cols == 0 {
        return Vec::new();
    }
    let transpose = cost.rows > cost.cols;
    let (n, m) = if transpose {
        (cost.cols, cost.rows)
    } else {
        (cost.rows, cost.cols)
    };
    let a = |i: usize, j: usize| {
        if transpose {
            cost.at(j, i)
        } else {
            cost.at(i, j)
        }
    };
    // 1-based arrays; index 0 is the virtual column/row of the algorithm.
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    let mut p = vec![0usize; m + 1]; // p[j]: row matched to column j
    let mut way = vec![0usize; m + 1];
    let mut minv = vec![f64::INFINITY; m + 1];
    let mut used = vec![false; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        minv.iter_mut().for_each(|x| *x = f64::INFINITY);
        used.iter_mut().for_each(|x| *x = false);
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if !used[j] {
                    let cur = a(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            if j1 == 0 {
                // Only reachable with non-finite costs; stop rather than loop forever.
                break;
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut pairs: Vec<(usize, usize)> = (1..=m)
        .filter(|&j| p[j] != 0)
        .map(|j| {
            if transpose {
                (j - 1, p[j] - 1)
            } else {
                (p[j] - 1, j - 1)
            }
        })
        .collect();
    pairs.sort_unstable();
    pairs
}

/// Assignment that only uses pairs for which `allowed(row, col)` holds: the largest number of
/// allowed pairs, and among those the cheapest (the KITTI devkit's `max_cost` trick).
///
/// Non-finite costs are treated as forbidden. The problem splits exactly into the connected
/// components of the allowed-pair graph, each solved on its own, so sparse scenes stay fast.
pub fn hungarian_gated(
    cost: &CostMatrix,
    allowed: impl Fn(usize, usize) -> bool,
) -> Vec<(usize, usize)> {
    let ok = |r: usize, c: usize| allowed(r, c) && cost.at(r, c).is_finite();
    let (n, m) = (cost.rows, cost.cols);
    // Union-find over rows 0..n and columns n..n+m.
    let mut parent: Vec<usize> = (0..n + m).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let mut any = false;
    for r in 0..n {
        for c in 0..m {
            if ok(r, c) {
                any = true;
                let (a, b) = (find(&mut parent, r), find(&mut parent, n + c));
                if a != b {
                    parent[a] = b;
                }
            }
        }
    }
    if !any {
        return Vec::new();
    }
    let mut groups: std::collections::BTreeMap<usize, (Vec<usize>, Vec<usize>)> =
        std::collections::BTreeMap::new();
    for r in 0..n {
        let root = find(&mut parent, r);
        groups.entry(root).or_default().0.push(r);
    }
    for c in 0..m {
        let root = find(&mut parent, n + c);
        groups.entry(root).or_default().1.push(c);
    }
    let mut pairs = Vec::new();
    for (rows, cols) in groups.values() {
        if rows.is_empty() || cols.is_empty() {
            continue;
        }
        let mut finite_sum = 0.0f64;
        for &r in rows {
            for &c in cols {
                if ok(r, c) {
                    finite_sum += cost.at(r, c).abs();
                }
            }
        }
        // Larger than the total of any set of allowed pairs, so cardinality comes first.
        let big = 2.0 * finite_sum + 1.0;
        let sub = CostMatrix::from_fn(rows.len(), cols.len(), |i, j| {
            let (r, c) = (rows[i], cols[j]);
            if ok(r, c) {
                cost.at(r, c)
            } else {
                big
            }
        });
        for (i, j) in hungarian(&sub) {
            let (r, c) = (rows[i], cols[j]);
            if ok(r, c) {
                pairs.push((r, c));
            }
        }
    }
    pairs.sort_unstable();
    pairs
}

/// Greedy matching: repeatedly takes the cheapest remaining pair whose row and column are both
/// free, considering only pairs for which `allowed` holds. Sorted by row.
pub fn greedy(cost: &CostMatrix, allowed: impl Fn(usize, usize) -> bool) -> Vec<(usize, usize)> {
    let mut cands: Vec<(f64, usize, usize)> = Vec::new();
    for r in 0..cost.rows {
        for c in 0..cost.cols {
            let v = cost.at(r, c);
            if v.is_finite() && allowed(r, c) {
                cands.push((v, r, c));
            }
        }
    }
    cands.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut row_used = vec![false; cost.rows];
    let mut col_used = vec![false; cost.cols];
    let mut pairs = Vec::new();
    for (_, r, c) in cands {
        let (Some(ru), Some(cu)) = (row_used.get(r), col_used.get(c)) else {
            continue;
        };
        if !*ru && !*cu {
            row_used[r] = true;
            col_used[c] = true;
            pairs.push((r, c));
        }
    }
    pairs.sort_unstable();
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Minimum total cost over all injective maps of the smaller side into the larger.
    fn brute_force(cost: &CostMatrix) -> f64 {
        fn rec(cost: &CostMatrix, i: usize, used: &mut Vec<bool>, transpose: bool) -> f64 {
            let (n, m) = if transpose {
                (cost.cols(), cost.rows())
            } else {
                (cost.rows(), cost.cols())
            };
            if i == n {
                return 0.0;
            }
            let mut best = f64::INFINITY;
            for j in 0..m {
                if !used[j] {
                    used[j] = true;
                    let c = if transpose {
                        cost.at(j, i)
                    } else {
                        cost.at(i, j)
                    };
                    best = best.min(c + rec(cost, i + 1, used, transpose));
                    used[j] = false;
                }
            }
            best
        }
        let transpose = cost.rows() > cost.cols();
        let m = cost.rows().max(cost.cols());
        rec(cost, 0, &mut vec![false; m], transpose)
    }

    #[test]
    fn matches_brute_force_on_random_rectangular_matrices() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..400 {
            let rows = rng.random_range(0..6);
            let cols = rng.random_range(0..6);
            let cost = CostMatrix::from_fn(rows, cols, |_, _| {
                if rng.random_bool(0.2) {
                    rng.random_range(0..3) as f64 // ties
                } else {
                    rng.random_range(-10.0..10.0)
                }
            });
            let pairs = hungarian(&cost);
            assert_eq!(pairs.len(), rows.min(cols));
            let mut rs: Vec<_> = pairs.iter().map(|p| p.0).collect();
            let mut cs: Vec<_> = pairs.iter().map(|p| p.1).collect();
            rs.dedup();
            cs.sort_unstable();
            cs.dedup();
            assert_eq!(rs.len(), pairs.len());
            assert_eq!(cs.len(), pairs.len());
            let total: f64 = pairs.iter().map(|&(r, c)| cost.at(r, c)).sum();
            let best = if rows.min(cols) == 0 {
                0.0
            } else {
                brute_force(&cost)
            };
            assert!((total - best).abs() < 1e-9, "{total} vs {best} on {cost:?}");
        }
    }

    /// Best (cardinality, -cost) over all partial matchings of allowed pairs.
    fn brute_gated(cost: &CostMatrix, ok: &dyn Fn(usize, usize) -> bool) -> (usize, f64) {
        fn rec(
            cost: &CostMatrix,
            ok: &dyn Fn(usize, usize) -> bool,
            r: usize,
            used: &mut Vec<bool>,
        ) -> (usize, f64) {
            if r == cost.rows() {
                return (0, 0.0);
            }
            let mut best = rec(cost, ok, r + 1, used);
            for c in 0..cost.cols() {
                if !used[c] && ok(r, c) {
                    used[c] = true;
                    let (k, v) = rec(cost, ok, r + 1, used);
                    used[c] = false;
                    let cand = (k + 1, v + cost.at(r, c));
                    if cand.0 > best.0 || (cand.0 == best.0 && cand.1 < best.1 - 1e-12) {
                        best = cand;
                    }
                }
            }
            best
        }
        rec(cost, ok, 0, &mut vec![false; cost.cols()])
    }

    #[test]
    fn gated_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..300 {
            let rows = rng.random_range(0..6);
            let cols = rng.random_range(0..6);
            let cost = CostMatrix::from_fn(rows, cols, |_, _| rng.random_range(0.0..1.0));
            let mask: Vec<bool> = (0..rows * cols).map(|_| rng.random_bool(0.4)).collect();
            let ok = |r: usize, c: usize| mask[r * cols + c];
            let pairs = hungarian_gated(&cost, ok);
            let total: f64 = pairs.iter().map(|&(r, c)| cost.at(r, c)).sum();
            assert!(pairs.iter().all(|&(r, c)| ok(r, c)));
            let (k, best) = brute_gated(&cost, &ok);
            assert_eq!(pairs.len(), k);
            assert!((total - best).abs() < 1e-9);
        }
    }

    #[test]
    fn known_3x3_answer() {
        let c = [[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]];
        let m = CostMatrix::from_fn(3, 3, |r, k| c[r][k]);
        assert_eq!(hungarian(&m), vec![(0, 1), (1, 0), (2, 2)]);
    }

    #[test]
    fn gated_prefers_cardinality_then_cost() {
        // Pair (0,0) alone is cheapest, but (0,1)+(1,0) matches two.
        let m = CostMatrix::from_fn(2, 2, |r, c| [[0.1, 0.5], [0.6, 9.0]][r][c]);
        let pairs = hungarian_gated(&m, |r, c| !(r == 1 && c == 1));
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
        let none = hungarian_gated(&m, |_, _| false);
        assert!(none.is_empty());
    }

    #[test]
    fn greedy_takes_cheapest_first() {
        let m = CostMatrix::from_fn(2, 2, |r, c| [[0.1, 0.2], [0.15, 9.0]][r][c]);
        assert_eq!(greedy(&m, |_, _| true), vec![(0, 0), (1, 1)]);
        assert_eq!(greedy(&m, |r, c| m.at(r, c) < 1.0), vec![(0, 0)]);
    }
}
