use std::f64::consts::PI;

/// Wraps an angle to (-pi, pi].
///
/// Every yaw that leaves a filter or a file goes through here, so comparisons never see 2*pi jumps.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    let mut r = a.rem_euclid(2.0 * PI); // [0, 2pi)
    if r > PI {
        r -= 2.0 * PI;
    }
    r
}

/// Smallest signed difference `a - b`, wrapped to (-pi, pi].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    wrap_angle(a - b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wraps_into_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-14.15) - (-14.15 + 4.0 * PI)).abs() < 1e-12);
        assert_eq!(wrap_angle(0.5), 0.5);
        assert!((angle_diff(PI - 0.1, -PI + 0.1) - (-0.2)).abs() < 1e-12);
    }
}
