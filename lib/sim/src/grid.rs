//! A uniform spatial grid for neighbour queries, so that car following, social forces and
//! yielding cost O(n log n) per step instead of O(n^2). Cells are kept as a sorted array, which
//! makes queries deterministic (no hash-map iteration order).

use nalgebra::Vector2;

/// Items (by index) bucketed into square cells.
#[derive(Debug, Clone)]
pub struct SpatialGrid {
    cell: f64,
    entries: Vec<(u64, usize)>,
}

fn key(ix: i64, iy: i64) -> u64 {
    // Interleave-free packing: 32 bits each, offset to keep keys non-negative.
    (((ix + (1 << 31)) as u64) << 32) | ((iy + (1 << 31)) as u64 & 0xffff_ffff)
}

impl SpatialGrid {
    /// Buckets `points` (item i at `points[i]`) into cells of side `cell` metres.
    pub fn build(points: impl IntoIterator<Item = Vector2<f64>>, cell: f64) -> Self {
        let mut entries: Vec<(u64, usize)> = points
            .into_iter()
            .enumerate()
            .map(|(i, p)| {
                (
                    key((p.x / cell).floor() as i64, (p.y / cell).floor() as i64),
                    i,
                )
            })
            .collect();
        entries.sort_unstable();
        Self { cell, entries }
    }

    /// Calls `f` with every item whose cell intersects the square of half-side `radius` around
    /// `centre`, in a deterministic order (nothing for a negative radius). Callers filter by
    /// exact distance.
    pub fn for_each_near(&self, centre: Vector2<f64>, radius: f64, mut f: impl FnMut(usize)) {
        if radius < 0.0 {
            return;
        }
        let lo = ((centre - Vector2::repeat(radius)) / self.cell).map(f64::floor);
        let hi = ((centre + Vector2::repeat(radius)) / self.cell).map(f64::floor);
        for ix in lo.x as i64..=hi.x as i64 {
            for iy in lo.y as i64..=hi.y as i64 {
                let k = key(ix, iy);
                let start = self.entries.partition_point(|e| e.0 < k);
                for e in self.entries.iter().skip(start).take_while(|e| e.0 == k) {
                    f(e.1);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_exactly_the_near_items() {
        let pts: Vec<Vector2<f64>> = (0..100)
            .map(|i| Vector2::new(i as f64 * 1.5 - 70.0, (i % 7) as f64))
            .collect();
        let grid = SpatialGrid::build(pts.iter().copied(), 4.0);
        let c = Vector2::new(-10.0, 3.0);
        let mut found = Vec::new();
        grid.for_each_near(c, 5.0, |i| {
            if (pts[i] - c).norm() <= 5.0 {
                found.push(i);
            }
        });
        found.sort_unstable();
        let brute: Vec<usize> = (0..100).filter(|&i| (pts[i] - c).norm() <= 5.0).collect();
        assert_eq!(found, brute);
        assert!(!brute.is_empty());
    }
}
