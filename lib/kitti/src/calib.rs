use std::path::Path;

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Point3, Rotation3, UnitQuaternion, Vector3};
use ppt_geometry::{wrap_angle, yaw_of, Box3, Pose};

use crate::error::{parse_numbers, read_file, KittiError};

/// Width of KITTI tracking images in pixels, used to clip projected boxes.
pub const IMAGE_WIDTH: f64 = 1242.0;
/// Height of KITTI tracking images in pixels.
pub const IMAGE_HEIGHT: f64 = 375.0;

/// A box as KITTI writes it: camera frame, bottom centre, dimensions (h, w, l) and yaw `ry` about
/// the camera's y axis (0 = facing camera +x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CamBox {
    /// Height, in metres.
    pub h: f64,
    /// Width, in metres.
    pub w: f64,
    /// Length, in metres.
    pub l: f64,
    /// Bottom centre x (right), in metres.
    pub x: f64,
    /// Bottom centre y (down), in metres: the box spans `y - h` to `y`.
    pub y: f64,
    /// Bottom centre z (forward), in metres.
    pub z: f64,
    /// Yaw about the camera's y axis, in radians.
    pub ry: f64,
}

impl CamBox {
    /// The box as an upright box in a rigidly rotated copy of the camera frame (x = z_cam,
    /// y = -x_cam, z = -y_cam): overlaps are exactly the devkit's, no calibration needed.
    pub fn upright_box(&self) -> Box3 {
        Box3::new(
            Point3::new(self.z, -self.x, -(self.y - self.h / 2.0)),
            Vector3::new(self.l, self.w, self.h),
            wrap_angle(-self.ry - std::f64::consts::FRAC_PI_2),
        )
    }
}

/// The calibration of one sequence, reduced to what the pipeline needs: the pose of the rectified
/// camera in `base_link` and the projection matrix of the left colour camera.
#[derive(Debug, Clone, PartialEq)]
pub struct Calib {
    /// `base_link <- camera`: maps rectified-camera points into the vehicle (IMU) frame.
    pub cam_to_base: Pose,
    /// `P2`, projecting rectified-camera points into image 2.
    pub p2: Matrix3x4<f64>,
    /// The exact 4x4 product `inv(Tr_imu_velo) inv(Tr_velo_cam) inv(R_rect)` from the file;
    /// `cam_to_base` is its nearest rigid transform.
    pub cam_to_base_matrix: Matrix4<f64>,
}

impl Calib {
    /// Loads a KITTI tracking calib file (`P0:`..`P3:`, `R_rect`, `Tr_velo_cam`, `Tr_imu_velo`).
    pub fn load(path: &Path) -> Result<Self, KittiError> {
        let text = read_file(path)?;
        Self::parse(&text, path)
    }

    /// Parses the text of a calib file; `path` only names it in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, KittiError> {
        let entry = |key: &str, n: usize| -> Result<Vec<f64>, KittiError> {
            let line = text
                .lines()
                .find(|l| {
                    let mut it = l.split_whitespace();
                    it.next().map(|k| k.trim_end_matches(':')) == Some(key)
                })
                .ok_or_else(|| KittiError::invalid(path, format!("missing entry {key}")))?;
            let fields: Vec<&str> = line.split_whitespace().skip(1).collect();
            let values = parse_numbers(&fields)
                .map_err(|e| KittiError::invalid(path, format!("entry {key}: {e}")))?;
            if values.len() != n {
                return Err(KittiError::invalid(
                    path,
                    format!("entry {key}: expected {n} numbers, found {}", values.len()),
                ));
            }
            Ok(values)
        };
        let p2 = Matrix3x4::from_row_slice(&entry("P2", 12)?);
        let r_rect = Matrix3::from_row_slice(&entry("R_rect", 9)?);
        let velo_cam = rigid_from_row_major(&entry("Tr_velo_cam", 12)?);
        let imu_velo = rigid_from_row_major(&entry("Tr_imu_velo", 12)?);

        let mut rect = Matrix4::identity();
        rect.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_rect);
        let inv = |m: &Matrix4<f64>, what: &str| {
            m.try_inverse()
                .ok_or_else(|| KittiError::invalid(path, format!("{what} is not invertible")))
        };
        let matrix =
            inv(&imu_velo, "Tr_imu_velo")? * inv(&velo_cam, "Tr_velo_cam")? * inv(&rect, "R_rect")?;
        let rotation: Matrix3<f64> = matrix.fixed_view::<3, 3>(0, 0).into_owned();
        // A calibration is rigid: its rotation part is orthonormal (to the few 1e-6 of the
        // published numbers) with determinant +1. Anything else (a reflection, a scale, NaN) is
        // refused; nalgebra's `from_matrix` would iterate forever on a reflection.
        let orthonormal = (rotation.transpose() * rotation - Matrix3::identity()).amax() < 1e-2;
        let finite = matrix.iter().all(|v| v.is_finite());
        if !(finite && orthonormal && rotation.determinant() > 0.0) {
            return Err(KittiError::invalid(
                path,
                "Tr_imu_velo, Tr_velo_cam and R_rect do not make a rigid transform",
            ));
        }
        let rotation =
            Rotation3::from_matrix_eps(&rotation, f64::EPSILON, 1000, Rotation3::identity());
        let rotation = UnitQuaternion::from_rotation_matrix(&rotation);
        let translation = Vector3::new(matrix[(0, 3)], matrix[(1, 3)], matrix[(2, 3)]);
        Ok(Self {
            cam_to_base: Pose::from_parts(translation.into(), rotation),
            p2,
            cam_to_base_matrix: matrix,
        })
    }

    /// A calibration from its parts, e.g. as a bag carries them (`/tf_static` base_link ->
    /// camera, `/camera_info` P): `cam_to_base_matrix` is `cam_to_base`'s matrix.
    pub fn from_parts(cam_to_base: Pose, p2: Matrix3x4<f64>) -> Self {
        Self {
            cam_to_base,
            p2,
            cam_to_base_matrix: cam_to_base.to_homogeneous(),
        }
    }

    /// A KITTI camera-frame box as a `base_link` box (geometric centre, yaw about base z).
    pub fn cam_box_to_base(&self, b: &CamBox) -> Box3 {
        let center_cam = Point3::new(b.x, b.y - b.h / 2.0, b.z);
        let heading_cam = Vector3::new(b.ry.cos(), 0.0, -b.ry.sin());
        let heading = self.cam_to_base.rotation * heading_cam;
        Box3::new(
            self.cam_to_base * center_cam,
            Vector3::new(b.l, b.w, b.h),
            wrap_angle(yaw_of(&heading)),
        )
    }

    /// The exact inverse of [`Calib::cam_box_to_base`].
    ///
    /// The yaw is mapped so that the round trip is exact: among headings in the camera's x-z plane,
    /// the one whose projection onto base_link's ground plane has the box's yaw.
    pub fn base_box_to_cam(&self, b: &Box3) -> CamBox {
        let center = self.cam_to_base.inverse_transform_point(&b.center);
        let (s, c) = b.yaw.sin_cos();
        // Headings with this yaw span the vertical half-plane through (c, s, 0); its normal:
        let normal_cam = self
            .cam_to_base
            .rotation
            .inverse_transform_vector(&Vector3::new(-s, c, 0.0));
        let mut ry = normal_cam.x.atan2(normal_cam.z);
        let heading = self.cam_to_base.rotation * Vector3::new(ry.cos(), 0.0, -ry.sin());
        if heading.x * c + heading.y * s < 0.0 {
            ry += std::f64::consts::PI;
        }
        CamBox {
            h: b.size.z,
            w: b.size.y,
            l: b.size.x,
            x: center.x,
            y: center.y + b.size.z / 2.0,
            z: center.z,
            ry: wrap_angle(ry),
        }
    }

    /// The 2D box `[x1, y1, x2, y2]` of a camera-frame box in image 2, clipped to the image, or
    /// `None` when the box is entirely behind the camera or outside the image.
    pub fn project_to_image(&self, b: &CamBox) -> Option<[f64; 4]> {
        let (s, c) = b.ry.sin_cos();
        let mut bounds = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut any = false;
        for (dx, dz) in [(1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0)] {
            for dy in [0.0, -b.h] {
                let (lx, lz) = (dx * b.l / 2.0, dz * b.w / 2.0);
                // Rotation about camera y by ry: x' = c*x + s*z, z' = -s*x + c*z.
                let p = nalgebra::Vector4::new(
                    b.x + c * lx + s * lz,
                    b.y + dy,
                    b.z - s * lx + c * lz,
                    1.0,
                );
                let q = self.p2 * p;
                if q.z <= 0.1 {
                    continue;
                }
                any = true;
                let (u, v) = (q.x / q.z, q.y / q.z);
                bounds = [
                    bounds[0].min(u),
                    bounds[1].min(v),
                    bounds[2].max(u),
                    bounds[3].max(v),
                ];
            }
        }
        if !any {
            return None;
        }
        let clipped = [
            bounds[0].clamp(0.0, IMAGE_WIDTH),
            bounds[1].clamp(0.0, IMAGE_HEIGHT),
            bounds[2].clamp(0.0, IMAGE_WIDTH),
            bounds[3].clamp(0.0, IMAGE_HEIGHT),
        ];
        (clipped[2] > clipped[0] && clipped[3] > clipped[1]).then_some(clipped)
    }
}

/// A 3x4 row-major rigid transform as a 4x4 homogeneous matrix.
fn rigid_from_row_major(v: &[f64]) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    for r in 0..3 {
        for c in 0..4 {
            m[(r, c)] = v[r * 4 + c];
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The calib file of KITTI tracking sequence 0003 (numbers are public calibration constants).
    const CALIB_0003: &str = "\
P2: 7.215377000000e+02 0.000000000000e+00 6.095593000000e+02 4.485728000000e+01 0.000000000000e+00 7.215377000000e+02 1.728540000000e+02 2.163791000000e-01 0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 2.745884000000e-03
R_rect 9.999239000000e-01 9.837760000000e-03 -7.445048000000e-03 -9.869795000000e-03 9.999421000000e-01 -4.278459000000e-03 7.402527000000e-03 4.351614000000e-03 9.999631000000e-01
Tr_velo_cam 7.533745000000e-03 -9.999714000000e-01 -6.166020000000e-04 -4.069766000000e-03 1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02 9.998621000000e-01 7.523790000000e-03 1.480755000000e-02 -2.717806000000e-01
Tr_imu_velo 9.999976000000e-01 7.553071000000e-04 -2.035826000000e-03 -8.086759000000e-01 -7.854027000000e-04 9.998898000000e-01 -1.482298000000e-02 3.195559000000e-01 2.024406000000e-03 1.482454000000e-02 9.998881000000e-01 -7.997231000000e-01
";

    fn calib() -> Calib {
        Calib::parse(CALIB_0003, Path::new("0003.txt")).unwrap()
    }

    /// Every KITTI calib file at hand passes the rigidity check (skipped without the data).
    #[test]
    fn the_kitti_calib_files_are_rigid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti/calib");
        let Ok(entries) = std::fs::read_dir(&dir) else {
            return;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            Calib::load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        }
    }

    /// Found by `ppt bench fuzz` (target kitti, variant calib): `Tr_velo_cam` with its middle
    /// row negated is a reflection, not a rotation; nalgebra's `Rotation3::from_matrix` iterates
    /// until it converges, which it never did for it, so `Calib::parse` never returned. It is
    /// refused now, as a transform that is not rigid.
    #[test]
    fn a_reflection_in_the_calibration_is_refused_not_a_hang() {
        let text = CALIB_0003.replace(
            "1.480249000000e-02 7.280733000000e-04 -9.998902000000e-01 -7.631618000000e-02",
            "-1.480249000000e-02 -7.280733000000e-04 9.998902000000e-01 7.631618000000e-02",
        );
        assert_ne!(text, CALIB_0003);
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(Calib::parse(&text, Path::new("0003.txt")).map(drop));
        });
        let parsed = rx.recv_timeout(std::time::Duration::from_secs(10));
        let err = parsed
            .expect("Calib::parse did not return within 10 s")
            .unwrap_err();
        assert!(err.to_string().contains("rigid"), "{err}");
    }

    #[test]
    fn camera_origin_and_axes_in_base_link() {
        let c = calib();
        // Hand computation with the 0003 numbers: the camera origin in the LiDAR frame is
        // -R^T t of Tr_velo_cam = (0.2729, -0.0020, -0.0723); in the IMU frame it is
        // R'^T (p - t') of Tr_imu_velo = (1.0833, -0.3099, 0.7299).
        let o = c.cam_to_base * Point3::origin();
        assert!((o.x - 1.0833).abs() < 1e-3, "x {}", o.x);
        assert!((o.y - -0.3099).abs() < 1e-3, "y {}", o.y);
        assert!((o.z - 0.7299).abs() < 1e-3, "z {}", o.z);
        // Camera z (forward) is base x, camera x (right) is base -y, camera y (down) is base -z.
        let r = c.cam_to_base.rotation;
        assert!((r * Vector3::z() - Vector3::x()).norm() < 0.03);
        assert!((r * Vector3::x() - -Vector3::y()).norm() < 0.03);
        assert!((r * Vector3::y() - -Vector3::z()).norm() < 0.03);
    }

    #[test]
    fn rigid_approximation_matches_file_matrix() {
        let c = calib();
        let p = Point3::new(3.42, 1.6842, 4.8365);
        let exact = c.cam_to_base_matrix * p.to_homogeneous();
        let rigid = c.cam_to_base * p;
        assert!((Vector3::new(exact.x, exact.y, exact.z) - rigid.coords).norm() < 1e-5);
    }

    #[test]
    fn box_round_trips_to_1e9() {
        let c = calib();
        for (i, ry) in [-3.1, -1.5919, 0.0, 0.7, 1.553, 3.0].iter().enumerate() {
            let b = CamBox {
                h: 1.46,
                w: 1.58,
                l: 3.89,
                x: 3.42 + i as f64,
                y: 1.68,
                z: 4.83 + 7.0 * i as f64,
                ry: *ry,
            };
            let back = c.base_box_to_cam(&c.cam_box_to_base(&b));
            for (a, e) in [
                (back.x, b.x),
                (back.y, b.y),
                (back.z, b.z),
                (back.h, b.h),
                (back.w, b.w),
                (back.l, b.l),
            ] {
                assert!((a - e).abs() < 1e-9);
            }
            assert!(
                ppt_geometry::angle_diff(back.ry, b.ry).abs() < 1e-9,
                "ry {} -> {}",
                b.ry,
                back.ry
            );
            let base = c.cam_box_to_base(&b);
            let again = c.cam_box_to_base(&c.base_box_to_cam(&base));
            assert!((again.center - base.center).norm() < 1e-9);
            assert!(ppt_geometry::angle_diff(again.yaw, base.yaw).abs() < 1e-9);
        }
    }

    #[test]
    fn car_ahead_faces_forward() {
        // A car 20 m ahead of the camera driving away (ry = -pi/2) faces base +x.
        let c = calib();
        let b = c.cam_box_to_base(&CamBox {
            h: 1.5,
            w: 1.6,
            l: 4.0,
            x: 0.0,
            y: 1.7,
            z: 20.0,
            ry: -std::f64::consts::FRAC_PI_2,
        });
        assert!(b.yaw.abs() < 0.03, "yaw {}", b.yaw);
        assert!((b.center.x - 21.08).abs() < 0.1 && b.center.y.abs() < 0.5);
        // Its centre is 0.75 m above its bottom, the bottom 1.7 m below the camera.
        assert!((b.center.z - (0.7299 - 1.7 + 0.75)).abs() < 0.4);
    }

    #[test]
    fn projection_of_first_detection() {
        // First PointRCNN detection of 0003, frame 0: its 2D box is 891.8 196.3 1241.0 374.0.
        let c = calib();
        let b = CamBox {
            h: 1.4632,
            w: 1.5834,
            l: 3.8898,
            x: 3.4200,
            y: 1.6842,
            z: 4.8365,
            ry: -1.5919,
        };
        let [x1, y1, x2, y2] = c.project_to_image(&b).unwrap();
        assert!(
            (x1 - 891.8).abs() < 15.0 && (y1 - 196.3).abs() < 15.0,
            "{x1} {y1}"
        );
        assert!(
            (x2 - 1241.0).abs() < 2.0 && (y2 - 374.0).abs() < 2.0,
            "{x2} {y2}"
        );
    }

    #[test]
    fn missing_entry_is_named() {
        let err = Calib::parse("P2: 1 2 3", Path::new("x/calib.txt"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("x/calib.txt") && err.contains("P2"), "{err}");
        let err = Calib::parse(
            &CALIB_0003.replace("Tr_imu_velo", "Tr_imu_xxx"),
            Path::new("c.txt"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("missing entry Tr_imu_velo"), "{err}");
    }
}
