use std::fmt::Write as _;
use std::path::Path;

use ppt_geometry::{wrap_angle, Box3, ObjectClass, Pose};

use crate::calib::{Calib, CamBox};
use crate::error::{parse_numbers, read_file, KittiError, Parsed, SkippedLine};

/// The object types of KITTI labels and results.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum KittiType {
    /// `Car`: a passenger car.
    Car,
    /// `Van`; the pipeline treats it as a car.
    Van,
    /// `Truck`: a truck (the pipeline writes trailers as trucks too).
    Truck,
    /// `Pedestrian`: a standing or walking person.
    Pedestrian,
    /// `Person_sitting`; the pipeline treats it as a pedestrian.
    PersonSitting,
    /// `Person` (676 labels in the validation sequences, none in the train ones); the pipeline
    /// treats it as a pedestrian. The KITTI evaluation scores it neither as `Pedestrian` nor
    /// as the ignored `Person_sitting` (see `crate::devkit`).
    Person,
    /// `Cyclist`: a bicycle with its rider.
    Cyclist,
    /// `Tram`; the pipeline treats it as a bus (and writes buses as trams).
    Tram,
    /// `Misc`: an object of none of the other types.
    Misc,
    /// `DontCare`: an image region with unlabelled objects, where the KITTI evaluation ignores
    /// detections.
    DontCare,
}

impl KittiType {
    /// Parses the type column of a label file (`Car`, `Person_sitting`, ...).
    pub fn from_name(s: &str) -> Option<Self> {
        Some(match s {
            "Car" => Self::Car,
            "Van" => Self::Van,
            "Truck" => Self::Truck,
            "Pedestrian" => Self::Pedestrian,
            "Person_sitting" => Self::PersonSitting,
            "Person" => Self::Person,
            "Cyclist" => Self::Cyclist,
            "Tram" => Self::Tram,
            "Misc" => Self::Misc,
            "DontCare" => Self::DontCare,
            _ => return None,
        })
    }

    /// The name as KITTI files write it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Car => "Car",
            Self::Van => "Van",
            Self::Truck => "Truck",
            Self::Pedestrian => "Pedestrian",
            Self::PersonSitting => "Person_sitting",
            Self::Person => "Person",
            Self::Cyclist => "Cyclist",
            Self::Tram => "Tram",
            Self::Misc => "Misc",
            Self::DontCare => "DontCare",
        }
    }

    /// The nearest `ObjectClassification` class; `None` for DontCare regions.
    pub fn object_class(self) -> Option<ObjectClass> {
        Some(match self {
            Self::Car | Self::Van => ObjectClass::Car,
            Self::Truck => ObjectClass::Truck,
            Self::Tram => ObjectClass::Bus,
            Self::Pedestrian | Self::PersonSitting | Self::Person => ObjectClass::Pedestrian,
            Self::Cyclist => ObjectClass::Bicycle,
            Self::Misc => ObjectClass::Unknown,
            Self::DontCare => return None,
        })
    }

    /// The KITTI type written for a pipeline class (for results files).
    pub fn from_class(class: ObjectClass) -> Self {
        match class {
            ObjectClass::Car => Self::Car,
            ObjectClass::Truck | ObjectClass::Trailer => Self::Truck,
            ObjectClass::Bus => Self::Tram,
            ObjectClass::Pedestrian => Self::Pedestrian,
            ObjectClass::Bicycle | ObjectClass::Motorcycle => Self::Cyclist,
            ObjectClass::Unknown => Self::Misc,
        }
    }
}

/// One object line of a KITTI detection, label or tracking-result file.
#[derive(Debug, Clone, PartialEq)]
pub struct KittiObject {
    /// Frame number within the sequence, from 0.
    pub frame: u32,
    /// Track id for labels and tracking results; `None` for raw detections and DontCare (-1).
    pub track_id: Option<i64>,
    /// Object type.
    pub kind: KittiType,
    /// Truncation as the file writes it (tracking labels: 0 none, 1 partly, 2 fully out of the
    /// image); 0 for detections.
    pub truncated: f64,
    /// Occlusion state: 0 fully visible, 1 partly occluded, 2 largely occluded, 3 unknown; 0 for
    /// detections.
    pub occluded: i32,
    /// Observation angle of the object from the camera, in radians, in [-pi, pi].
    pub alpha: f64,
    /// 2D box in image 2: x1, y1, x2, y2.
    pub bbox2d: [f64; 4],
    /// The 3D box, in the rectified camera frame.
    pub cam: CamBox,
    /// Detector or tracker score; `None` for human labels.
    pub score: Option<f64>,
}

impl KittiObject {
    /// A map-frame track box as a KITTI tracking result of `frame`, in the camera frame of that
    /// frame (`base_from_map` is the inverse ego pose), or `None` when the box does not project
    /// into image 2: KITTI scores only what the camera sees.
    pub fn from_map_box(
        calib: &Calib,
        frame: u32,
        base_from_map: &Pose,
        id: u64,
        class: ObjectClass,
        bbox: &Box3,
        score: f64,
    ) -> Option<Self> {
        let cam = calib.base_box_to_cam(&bbox.transformed(base_from_map));
        let bbox2d = calib.project_to_image(&cam)?;
        Some(Self {
            frame,
            track_id: i64::try_from(id).ok(),
            kind: KittiType::from_class(class),
            truncated: 0.0,
            occluded: 0,
            alpha: wrap_angle(cam.ry - cam.x.atan2(cam.z)),
            bbox2d,
            cam,
            score: Some(score),
        })
    }
}

fn skipped(path: &Path, line: usize, reason: impl Into<String>) -> SkippedLine {
    SkippedLine {
        path: path.to_path_buf(),
        line,
        reason: reason.into(),
    }
}

/// Parses a PointRCNN detection file as distributed with AB3DMOT:
/// `frame,type,x1,y1,x2,y2,score,h,w,l,x,y,z,rot_y,alpha` with type 1 pedestrian, 2 car, 3 cyclist.
pub fn parse_detections(path: &Path) -> Result<Parsed<KittiObject>, KittiError> {
    Ok(parse_detections_text(&read_file(path)?, path))
}

/// [`parse_detections`] of a file's text; `path` only names it in the skipped lines.
pub fn parse_detections_text(text: &str, path: &Path) -> Parsed<KittiObject> {
    let mut out = Parsed::default();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 15 {
            out.skipped.push(skipped(
                path,
                i + 1,
                format!("expected 15 columns, found {}", fields.len()),
            ));
            continue;
        }
        let v = match parse_numbers(&fields) {
            Ok(v) => v,
            Err(e) => {
                out.skipped.push(skipped(path, i + 1, e));
                continue;
            }
        };
        let kind = match v[1] as i64 {
            1 => KittiType::Pedestrian,
            2 => KittiType::Car,
            3 => KittiType::Cyclist,
            t => {
                out.skipped
                    .push(skipped(path, i + 1, format!("unknown detection type {t}")));
                continue;
            }
        };
        if let Err(e) = check_frame(v[0]) {
            out.skipped.push(skipped(path, i + 1, e));
            continue;
        }
        out.items.push(KittiObject {
            frame: v[0] as u32,
            track_id: None,
            kind,
            truncated: 0.0,
            occluded: 0,
            alpha: v[14],
            bbox2d: [v[2], v[3], v[4], v[5]],
            cam: CamBox {
                h: v[7],
                w: v[8],
                l: v[9],
                x: v[10],
                y: v[11],
                z: v[12],
                ry: wrap_angle(v[13]),
            },
            score: Some(v[6]),
        });
    }
    out
}

/// The largest frame number accepted (28 hours at 10 Hz; KITTI's longest sequence has 1,176
/// frames). Evaluations and imports index frames densely, so a larger number is a damaged line,
/// not a frame to allocate for.
pub const MAX_FRAME: u32 = 1_000_000;

/// `v` as a frame number: a whole number in `0..=MAX_FRAME`.
fn check_frame(v: f64) -> Result<(), String> {
    if v < 0.0 || v.fract() != 0.0 {
        return Err(format!("bad frame number {v}"));
    }
    if v > MAX_FRAME as f64 {
        return Err(format!(
            "frame number {v} above the largest accepted, {MAX_FRAME}"
        ));
    }
    Ok(())
}

/// Parses a KITTI tracking label file (17 columns) or tracking result file (18, the last a score).
/// Yaws are wrapped to (-pi, pi] (some trackers write them unwrapped).
pub fn parse_tracking_file(path: &Path) -> Result<Parsed<KittiObject>, KittiError> {
    Ok(parse_tracking_text(&read_file(path)?, path))
}

/// [`parse_tracking_file`] of a file's text; `path` only names it in the skipped lines.
pub fn parse_tracking_text(text: &str, path: &Path) -> Parsed<KittiObject> {
    let mut out = Parsed::default();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        if fields.len() != 17 && fields.len() != 18 {
            out.skipped.push(skipped(
                path,
                i + 1,
                format!("expected 17 or 18 columns, found {}", fields.len()),
            ));
            continue;
        }
        let Some(kind) = KittiType::from_name(fields[2]) else {
            out.skipped.push(skipped(
                path,
                i + 1,
                format!("unknown object type {:?}", fields[2]),
            ));
            continue;
        };
        let numeric: Vec<&str> = fields[..2].iter().chain(&fields[3..]).copied().collect();
        let v = match parse_numbers(&numeric) {
            Ok(v) => v,
            Err(e) => {
                out.skipped.push(skipped(path, i + 1, e));
                continue;
            }
        };
        if let Err(e) = check_frame(v[0]) {
            out.skipped.push(skipped(path, i + 1, e));
            continue;
        }
        if v[1].fract() != 0.0 || v[1].abs() > MAX_FRAME as f64 * 1e3 {
            out.skipped
                .push(skipped(path, i + 1, format!("bad track id {}", v[1])));
            continue;
        }
        // v: frame id trunc occ alpha x1 y1 x2 y2 h w l x y z ry [score]
        out.items.push(KittiObject {
            frame: v[0] as u32,
            track_id: (v[1] >= 0.0).then_some(v[1] as i64),
            kind,
            truncated: v[2],
            occluded: v[3] as i32,
            alpha: v[4],
            bbox2d: [v[5], v[6], v[7], v[8]],
            cam: CamBox {
                h: v[9],
                w: v[10],
                l: v[11],
                x: v[12],
                y: v[13],
                z: v[14],
                ry: wrap_angle(v[15]),
            },
            score: v.get(16).copied(),
        });
    }
    out
}

/// Writes objects in the KITTI tracking result format (label columns plus score), the input of
/// the KITTI and AB3DMOT evaluation scripts. Scores are written in full (shortest round-trip
/// form): probabilities near 1 differ beyond the sixth decimal, and the evaluation ranks tracks
/// by them.
pub fn write_tracking_results(objects: &[KittiObject]) -> String {
    let mut s = String::new();
    for o in objects {
        let c = &o.cam;
        let [x1, y1, x2, y2] = o.bbox2d;
        let _ = writeln!(
            s,
            "{} {} {} {} {} {:.6} {:.4} {:.4} {:.4} {:.4} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {}",
            o.frame,
            o.track_id.unwrap_or(-1),
            o.kind.name(),
            o.truncated,
            o.occluded,
            o.alpha,
            x1,
            y1,
            x2,
            y2,
            c.h,
            c.w,
            c.l,
            c.x,
            c.y,
            c.z,
            c.ry,
            o.score.unwrap_or(1.0)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn file(content: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(content.as_bytes()).unwrap();
        f
    }

    #[test]
    fn parses_detections_and_reports_bad_lines() {
        let f = file(
            "0,2,298.3125,165.1800,458.2292,293.4391,8.2981,1.9605,1.8137,4.7549,-4.5720,1.8435,13.5308,-2.1125,-1.7867\n\
             1,2,1,2,3\n\
             2,1,1,1,2,2,0.5,1.7,0.6,0.8,1,1,nan,0.1,0.1\n\
             3,9,1,1,2,2,0.5,1.7,0.6,0.8,1,1,10,0.1,0.1\n",
        );
        let p = parse_detections(f.path()).unwrap();
        assert_eq!(p.items.len(), 1);
        let d = &p.items[0];
        assert_eq!(
            (d.frame, d.kind, d.score),
            (0, KittiType::Car, Some(8.2981))
        );
        assert_eq!(d.cam.l, 4.7549);
        assert_eq!(p.skipped.len(), 3);
        assert_eq!(p.skipped[0].line, 2);
        assert!(p.skipped[0]
            .to_string()
            .ends_with(":2: expected 15 columns, found 5"));
        assert!(p.skipped[1].reason.contains("non-finite"));
        assert!(p.skipped[2].reason.contains("unknown detection type 9"));
    }

    #[test]
    fn frame_numbers_past_the_limit_are_skipped_lines_not_allocations() {
        let line = |frame: &str| {
            format!("{frame} 1 Car 0 0 0 100 100 200 200 1.5 1.6 4.0 1.0 1.5 10.0 0.0\n")
        };
        let f = file(&(line("0") + &line("1000000000") + &line(&MAX_FRAME.to_string())));
        let p = parse_tracking_file(f.path()).unwrap();
        assert_eq!(p.items.len(), 2);
        assert_eq!(p.skipped.len(), 1);
        assert!(
            p.skipped[0].reason.contains("above the largest"),
            "{:?}",
            p.skipped
        );
        let f = file("1e9,2,298.3,165.1,458.2,293.4,8.2,1.9,1.8,4.7,-4.5,1.8,13.5,-2.1,-1.7\n");
        let p = parse_detections(f.path()).unwrap();
        assert!(p.items.is_empty());
        assert_eq!(p.skipped.len(), 1);
    }

    #[test]
    fn parses_labels_results_and_round_trips() {
        let f = file(
            "0 -1 DontCare -1 -1 -10.000000 320.98 172.9 357.44 195.81 -1000 -1000 -1000 -10 -1 -1 -1\n\
             0 0 Van 0 0 -1.793451 296.744956 161.752147 455.226042 292.372804 2.000000 1.823255 4.433886 -4.552284 1.858523 13.410495 -2.115488\n\
             0 2 Car -1 -1 -10 316.5318 174.9458 351.7570 197.3898 1.6874 1.4925 3.5162 -21.5282 1.8563 56.3542 -17.3067 3.9265\n\
             0 2 Spaceship 0 0 0 0 0 0 0 1 1 1 0 0 0 0\n",
        );
        let p = parse_tracking_file(f.path()).unwrap();
        assert_eq!(p.items.len(), 3);
        assert_eq!(p.skipped.len(), 1);
        assert_eq!(p.items[0].track_id, None);
        assert_eq!(p.items[0].kind.object_class(), None);
        assert_eq!(p.items[1].kind.object_class(), Some(ObjectClass::Car));
        let pc3t = &p.items[2];
        assert_eq!(pc3t.score, Some(3.9265));
        assert!((pc3t.cam.ry - (-17.3067 + 6.0 * std::f64::consts::PI)).abs() < 1e-9);
        let again = file(&write_tracking_results(&p.items[1..]));
        let q = parse_tracking_file(again.path()).unwrap();
        assert_eq!(q.items.len(), 2);
        assert!((q.items[1].cam.z - pc3t.cam.z).abs() < 1e-6);
        assert_eq!(q.items[1].track_id, Some(2));
    }
}
