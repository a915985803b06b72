//! Arc-length parameterised polylines: the geometry every lane and sidewalk is made of.

use nalgebra::Vector2;

/// A 2D polyline with cumulative arc length, so that agents can be placed, advanced and projected
/// by their distance `s` along it.
#[derive(Debug, Clone)]
pub struct Path {
    points: Vec<Vector2<f64>>,
    cum: Vec<f64>,
}

impl Path {
    /// Builds a path from at least two points; consecutive duplicates are dropped.
    /// Returns `None` when fewer than two distinct points remain.
    pub fn new(points: Vec<Vector2<f64>>) -> Option<Self> {
        let mut pts: Vec<Vector2<f64>> = Vec::with_capacity(points.len());
        for p in points {
            if pts
                .last()
                .is_none_or(|q: &Vector2<f64>| (p - q).norm() > 1e-6)
            {
                pts.push(p);
            }
        }
        if pts.len() < 2 {
            return None;
        }
        let mut cum = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        cum.push(0.0);
        for w in pts.windows(2) {
            acc += (w[1] - w[0]).norm();
            cum.push(acc);
        }
        Some(Self { points: pts, cum })
    }

    /// Total arc length in metres.
    pub fn length(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// The first and last point.
    pub fn endpoints(&self) -> (Vector2<f64>, Vector2<f64>) {
        let first = self.points.first().copied().unwrap_or_else(Vector2::zeros);
        let last = self.points.last().copied().unwrap_or_else(Vector2::zeros);
        (first, last)
    }

    /// Index of the segment containing arc length `s` (clamped to the path).
    fn segment(&self, s: f64) -> usize {
        let n = self.points.len() - 1;
        let i = self.cum.partition_point(|&c| c <= s);
        i.saturating_sub(1).min(n - 1)
    }

    /// Position at arc length `s`, clamped to the ends.
    pub fn point_at(&self, s: f64) -> Vector2<f64> {
        let i = self.segment(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let len = self.cum[i + 1] - self.cum[i];
        let t = ((s - self.cum[i]) / len).clamp(0.0, 1.0);
        a + (b - a) * t
    }

    /// Heading (radians, about +z) of the segment at arc length `s`.
    pub fn heading_at(&self, s: f64) -> f64 {
        let i = self.segment(s);
        let d = self.points[i + 1] - self.points[i];
        d.y.atan2(d.x)
    }

    /// Unsigned curvature (1/m) around arc length `s`, from the heading change over +-2 m.
    pub fn curvature_at(&self, s: f64) -> f64 {
        let h = 2.0;
        let (s0, s1) = ((s - h).max(0.0), (s + h).min(self.length()));
        if s1 - s0 < 1e-6 {
            return 0.0;
        }
        ppt_geometry::angle_diff(self.heading_at(s1), self.heading_at(s0)).abs() / (s1 - s0)
    }

    /// Arc length of the point of the path closest to `p`, searching segments whose arc length
    /// lies within `[lo, hi]` (pass the full range for a global search).
    pub fn project(&self, p: Vector2<f64>, lo: f64, hi: f64) -> f64 {
        let first = self.segment(lo);
        let last = self.segment(hi);
        let mut best = (f64::INFINITY, lo.clamp(0.0, self.length()));
        for i in first..=last {
            let (a, b) = (self.points[i], self.points[i + 1]);
            let d = b - a;
            let len2 = d.norm_squared();
            let t = ((p - a).dot(&d) / len2).clamp(0.0, 1.0);
            let q = a + d * t;
            let dist = (p - q).norm_squared();
            if dist < best.0 {
                best = (dist, self.cum[i] + t * len2.sqrt());
            }
        }
        best.1
    }

    /// Signed lateral offset of `p` from the path at arc length `s` (positive to the left).
    #[cfg(test)]
    pub fn lateral_offset(&self, p: Vector2<f64>, s: f64) -> f64 {
        let q = self.point_at(s);
        let h = self.heading_at(s);
        let d = p - q;
        -h.sin() * d.x + h.cos() * d.y
    }

    /// A copy shifted sideways by `offset` metres (positive to the left), resampled every
    /// `step` metres so that curves stay smooth.
    pub fn offset(&self, offset: f64, step: f64) -> Option<Path> {
        let n = (self.length() / step).ceil().max(1.0) as usize;
        let pts = (0..=n)
            .map(|k| {
                let s = self.length() * k as f64 / n as f64;
                let h = self.normal_heading(s);
                self.point_at(s) + Vector2::new(-h.sin(), h.cos()) * offset
            })
            .collect();
        Path::new(pts)
    }

    /// Heading averaged over the two segments meeting near `s`, so offsets bend smoothly.
    fn normal_heading(&self, s: f64) -> f64 {
        let a = self.heading_at((s - 0.5).max(0.0));
        let b = self.heading_at((s + 0.5).min(self.length()));
        a + ppt_geometry::angle_diff(b, a) / 2.0
    }

    /// The sub-path between arc lengths `s0 < s1`.
    pub fn slice(&self, s0: f64, s1: f64) -> Option<Path> {
        let mut pts = vec![self.point_at(s0)];
        pts.extend(
            self.points
                .iter()
                .zip(&self.cum)
                .filter(|(_, &c)| c > s0 && c < s1)
                .map(|(p, _)| *p),
        );
        pts.push(self.point_at(s1));
        Path::new(pts)
    }
}

/// Samples a cubic Bezier curve between two poses: the smooth connector used at junctions.
pub fn bezier(p0: Vector2<f64>, h0: f64, p3: Vector2<f64>, h3: f64, step: f64) -> Option<Path> {
    let chord = (p3 - p0).norm();
    let k = 0.45 * chord;
    let p1 = p0 + Vector2::new(h0.cos(), h0.sin()) * k;
    let p2 = p3 - Vector2::new(h3.cos(), h3.sin()) * k;
    let n = ((chord * 1.3) / step).ceil().max(4.0) as usize;
    let pts = (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let u = 1.0 - t;
            p0 * (u * u * u) + p1 * (3.0 * u * u * t) + p2 * (3.0 * u * t * t) + p3 * (t * t * t)
        })
        .collect();
    Path::new(pts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_path_queries() {
        let p = Path::new(vec![Vector2::new(0.0, 0.0), Vector2::new(10.0, 0.0)]).unwrap();
        assert!((p.length() - 10.0).abs() < 1e-12);
        assert!((p.point_at(4.0) - Vector2::new(4.0, 0.0)).norm() < 1e-12);
        assert!((p.project(Vector2::new(3.0, 2.0), 0.0, 10.0) - 3.0).abs() < 1e-12);
        assert!((p.lateral_offset(Vector2::new(3.0, 2.0), 3.0) - 2.0).abs() < 1e-12);
        let o = p.offset(-1.5, 1.0).unwrap();
        assert!((o.point_at(0.0) - Vector2::new(0.0, -1.5)).norm() < 1e-9);
    }

    #[test]
    fn quarter_turn_bezier_has_expected_curvature() {
        let b = bezier(
            Vector2::new(0.0, 0.0),
            0.0,
            Vector2::new(10.0, 10.0),
            std::f64::consts::FRAC_PI_2,
            0.5,
        )
        .unwrap();
        // A quarter circle of radius 10 is 15.7 m long; the Bezier is close to it.
        assert!((b.length() - 15.7).abs() < 0.5, "{}", b.length());
        let k = b.curvature_at(b.length() / 2.0);
        assert!((k - 0.1).abs() < 0.03, "{k}");
    }
}
