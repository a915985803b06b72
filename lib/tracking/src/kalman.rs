//! Constant-velocity Kalman filter over (x, y, z, yaw, l, w, h, vx, vy, vz), AB3DMOT's model,
//! with its orientation-flip correction so a detector's 180-degree heading flips do not tear the
//! yaw estimate apart.

use nalgebra::{SMatrix, SVector};
use ppt_geometry::{wrap_angle, Box3};
use std::f64::consts::{FRAC_PI_2, PI};

use crate::config::KalmanConfig;

/// Filter state vector.
pub type State = SVector<f64, 10>;
/// Filter state covariance.
pub type StateCov = SMatrix<f64, 10, 10>;
/// Measurement (x, y, z, yaw, l, w, h).
pub type Measurement = SVector<f64, 7>;

/// The measurement vector of a box.
pub fn measurement_of(b: &Box3) -> Measurement {
    Measurement::from_column_slice(&[
        b.center.x, b.center.y, b.center.z, b.yaw, b.size.x, b.size.y, b.size.z,
    ])
}

/// Flips a measured yaw by pi when it points more than 90 degrees away from `reference`
/// (AB3DMOT's orientation correction); the result is in (-pi, pi].
pub fn flip_toward(yaw: f64, reference: f64) -> f64 {
    let y = wrap_angle(yaw);
    if wrap_angle(y - reference).abs() > FRAC_PI_2 {
        wrap_angle(y + PI)
    } else {
        y
    }
}

/// One track's filter.
#[derive(Debug, Clone)]
pub struct KalmanFilter {
    x: State,
    p: StateCov,
}

impl KalmanFilter {
    /// Starts a filter at a detection with zero velocity and the configured initial variance.
    pub fn new(b: &Box3, cfg: &KalmanConfig) -> Self {
        let z = measurement_of(b);
        let mut x = State::zeros();
        x.fixed_rows_mut::<7>(0).copy_from(&z);
        x[3] = wrap_angle(x[3]);
        let p = StateCov::from_diagonal(&SVector::from_column_slice(&cfg.initial_variance));
        Self { x, p }
    }

    /// Moves the state `dt_s` seconds forward.
    pub fn predict(&mut self, dt_s: f64, cfg: &KalmanConfig) {
        let mut f = StateCov::identity();
        f[(0, 7)] = dt_s;
        f[(1, 8)] = dt_s;
        f[(2, 9)] = dt_s;
        self.x = f * self.x;
        self.x[3] = wrap_angle(self.x[3]);
        let scale = dt_s / cfg.nominal_dt_s;
        let q = StateCov::from_diagonal(&(SVector::from_column_slice(&cfg.process_noise) * scale));
        self.p = f * self.p * f.transpose() + q;
    }

    /// Innovation (yaw flip-corrected and wrapped) and its covariance for a box.
    fn innovation(&self, b: &Box3, cfg: &KalmanConfig) -> (Measurement, SMatrix<f64, 7, 7>) {
        let mut z = measurement_of(b);
        z[3] = flip_toward(z[3], self.x[3]);
        let mut y = z - self.x.fixed_rows::<7>(0);
        y[3] = wrap_angle(y[3]);
        let r = SMatrix::<f64, 7, 7>::from_diagonal(&SVector::from_column_slice(
            &cfg.measurement_noise,
        ));
        let s = self.p.fixed_view::<7, 7>(0, 0) + r;
        (y, s)
    }

    /// Mahalanobis distance of a box from the predicted measurement; infinite if degenerate.
    pub fn mahalanobis(&self, b: &Box3, cfg: &KalmanConfig) -> f64 {
        let (y, s) = self.innovation(b, cfg);
        match s.cholesky() {
            Some(ch) => (y.transpose() * ch.solve(&y))[(0, 0)].max(0.0).sqrt(),
            None => f64::INFINITY,
        }
    }

    /// Fuses a detection into the state.
    pub fn update(&mut self, b: &Box3, cfg: &KalmanConfig) {
        let (y, s) = self.innovation(b, cfg);
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let pht = self.p.fixed_view::<10, 7>(0, 0).into_owned();
        let k = pht * s_inv;
        self.x += k * y;
        self.x[3] = wrap_angle(self.x[3]);
        let mut ikh = StateCov::identity();
        let mut kh = ikh.fixed_view_mut::<10, 7>(0, 0);
        kh -= &k;
        // Joseph form keeps P symmetric positive definite.
        let r = SMatrix::<f64, 7, 7>::from_diagonal(&SVector::from_column_slice(
            &cfg.measurement_noise,
        ));
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
    }

    /// State vector.
    pub fn state(&self) -> &State {
        &self.x
    }

    /// State covariance.
    pub fn covariance(&self) -> &StateCov {
        &self.p
    }

    /// The box the state describes (sizes clamped to stay positive).
    pub fn bbox(&self) -> Box3 {
        let x = &self.x;
        Box3::new(
            nalgebra::Point3::new(x[0], x[1], x[2]),
            nalgebra::Vector3::new(x[4].max(1e-3), x[5].max(1e-3), x[6].max(1e-3)),
            wrap_angle(x[3]),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrackerConfig;
    use nalgebra::{Point3, Vector3};

    fn cfg() -> KalmanConfig {
        TrackerConfig::ab3dmot().unwrap().kalman
    }

    fn boxed(x: f64, yaw: f64) -> Box3 {
        Box3::new(Point3::new(x, 0.0, 0.0), Vector3::new(4.0, 2.0, 1.5), yaw)
    }

    #[test]
    fn flip_correction() {
        assert!((flip_toward(PI - 0.1, 0.0) - (-0.1)).abs() < 1e-12);
        assert!((flip_toward(0.3, 0.0) - 0.3).abs() < 1e-12);
        // Across the +-pi seam: 3.1 vs -3.1 are 0.083 rad apart, no flip.
        assert!((flip_toward(3.1, -3.1) - 3.1).abs() < 1e-12);
    }

    #[test]
    fn learns_constant_velocity() {
        let c = cfg();
        let mut kf = KalmanFilter::new(&boxed(0.0, 0.0), &c);
        for k in 1..=30 {
            kf.predict(0.1, &c);
            kf.update(&boxed(k as f64 * 0.5, 0.0), &c); // 5 m/s
        }
        assert!((kf.state()[7] - 5.0).abs() < 0.05, "vx = {}", kf.state()[7]);
        kf.predict(0.1, &c);
        assert!((kf.state()[0] - 15.5).abs() < 0.05);
    }

    #[test]
    fn flipped_detection_does_not_turn_track() {
        let c = cfg();
        let mut kf = KalmanFilter::new(&boxed(0.0, 0.2), &c);
        kf.predict(0.1, &c);
        kf.update(&boxed(0.0, 0.2 + PI), &c);
        assert!((kf.state()[3] - 0.2).abs() < 1e-9);
        assert!(kf.mahalanobis(&boxed(0.0, 0.2 - PI), &c) < 1e-9);
        assert!(kf.mahalanobis(&boxed(3.0, 0.2), &c) > 0.5);
    }
}
