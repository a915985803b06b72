use std::path::Path;

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use ppt_geometry::Pose;

use crate::error::{parse_numbers, read_file, KittiError, Parsed, SkippedLine};

/// Earth radius used by the KITTI devkit's Mercator projection, in metres.
const EARTH_RADIUS: f64 = 6_378_137.0;

/// One oxts line: the fields the pipeline uses (position, attitude, velocities).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OxtsRecord {
    /// Latitude, in degrees.
    pub lat: f64,
    /// Longitude, in degrees.
    pub lon: f64,
    /// Altitude, in metres.
    pub alt: f64,
    /// Roll about the vehicle's x axis, in radians.
    pub roll: f64,
    /// Pitch about the vehicle's y axis, in radians.
    pub pitch: f64,
    /// Heading, in radians, counter-clockwise from east.
    pub yaw: f64,
    /// Velocity towards north, m/s.
    pub vn: f64,
    /// Velocity towards east, m/s.
    pub ve: f64,
    /// Forward velocity in the vehicle frame, m/s.
    pub vf: f64,
    /// Leftward velocity in the vehicle frame, m/s.
    pub vl: f64,
}

/// Parses an oxts file (30 numbers a line). Bad lines are skipped and reported; the caller must
/// decide whether a missing frame is acceptable.
pub fn parse_oxts(path: &Path) -> Result<Parsed<OxtsRecord>, KittiError> {
    Ok(parse_oxts_text(&read_file(path)?, path))
}

/// [`parse_oxts`] of a file's text; `path` only names it in the skipped lines.
pub fn parse_oxts_text(text: &str, path: &Path) -> Parsed<OxtsRecord> {
    let mut out = Parsed::default();
    for (i, line) in text.lines().enumerate() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.is_empty() {
            continue;
        }
        let skip = |reason: String| SkippedLine {
            path: path.to_path_buf(),
            line: i + 1,
            reason,
        };
        if fields.len() != 30 {
            out.skipped
                .push(skip(format!("expected 30 columns, found {}", fields.len())));
            continue;
        }
        match parse_numbers(&fields[..12]) {
            Ok(v) => out.items.push(OxtsRecord {
                lat: v[0],
                lon: v[1],
                alt: v[2],
                roll: v[3],
                pitch: v[4],
                yaw: v[5],
                vn: v[6],
                ve: v[7],
                vf: v[8],
                vl: v[9],
            }),
            Err(e) => out.skipped.push(skip(e)),
        }
    }
    out
}

/// `map <- base_link` poses from oxts records, as the KITTI devkit computes them (Mercator scale
/// from the first latitude, rotation `Rz(yaw) Ry(pitch) Rx(roll)`), with the translation of the
/// first record subtracted so that `map`'s origin is the first pose.
pub fn poses_from_oxts(records: &[OxtsRecord]) -> Vec<Pose> {
    let Some(first) = records.first() else {
        return Vec::new();
    };
    let scale = (first.lat * std::f64::consts::PI / 180.0).cos();
    let mercator = |r: &OxtsRecord| {
        Vector3::new(
            scale * EARTH_RADIUS * r.lon.to_radians(),
            scale * EARTH_RADIUS * ((90.0 + r.lat) * std::f64::consts::PI / 360.0).tan().ln(),
            r.alt,
        )
    };
    let origin = mercator(first);
    records
        .iter()
        .map(|r| {
            let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), r.yaw)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), r.pitch)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r.roll);
            Pose::from_parts(Translation3::from(mercator(r) - origin), rotation)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(lat: f64, lon: f64, yaw: f64) -> OxtsRecord {
        OxtsRecord {
            lat,
            lon,
            alt: 100.0,
            roll: 0.0,
            pitch: 0.0,
            yaw,
            vn: 0.0,
            ve: 0.0,
            vf: 0.0,
            vl: 0.0,
        }
    }

    #[test]
    fn east_and_north_steps() {
        // 1e-5 degrees of longitude at 49 deg latitude: cos(49) * r * 1e-5 * pi / 180 = 0.7304 m east.
        // 1e-5 degrees of latitude: ~ r * cos(49) * 1e-5 * pi/180 / cos(49) = 1.1132 m north
        // (Mercator y grows as 1/cos(lat), the scale multiplies by cos(lat0)).
        let poses = poses_from_oxts(&[
            rec(49.0, 8.0, 0.3),
            rec(49.0, 8.00001, 0.3),
            rec(49.00001, 8.0, 0.3),
        ]);
        assert!(poses[0].translation.vector.norm() < 1e-9);
        let east = poses[1].translation.vector;
        assert!(
            (east.x - 0.7304).abs() < 1e-3 && east.y.abs() < 1e-6,
            "{east:?}"
        );
        let north = poses[2].translation.vector;
        assert!(
            north.x.abs() < 1e-6 && (north.y - 1.1132).abs() < 1e-3,
            "{north:?}"
        );
        let heading = poses[0].rotation * Vector3::x();
        assert!((heading.y.atan2(heading.x) - 0.3).abs() < 1e-12);
    }
}
