//! `ppt render` over the sample bag and the output of `ppt run` on it: a GIF with one frame per
//! track stamp, a PNG range, an MP4 where ffmpeg is installed, and the errors for missing
//! topics, a missing /tf, an unreadable bag and an unknown extension.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn sample() -> PathBuf {
    common::workspace_root().join("bags/sample_urban")
}

/// `ppt run` on the sample bag, once for every test here: its output bag (/tracks,
/// /predictions).
fn run_bag() -> &'static Path {
    static RUN: OnceLock<tempfile::TempDir> = OnceLock::new();
    let dir = RUN.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run");
        common::ppt(&[
            "run",
            sample().to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--detector",
            "lidar_good",
        ]);
        dir
    });
    Box::leak(dir.path().join("run/bag").into_boxed_path())
}

/// A bag with only `/tracks`: three frames, each with a car and a car at NaN.
fn tracks_only_bag(dir: &Path) -> PathBuf {
    use nalgebra::{Point3, Vector3};
    use ppt_geometry::{Box3, ObjectClass};
    use ppt_pipeline::bagio::{offline_options, TypedBagWriter};
    use ppt_pipeline::convert::{tracked_objects_msg, TrackedState};

    let path = dir.join("tracks_only");
    let mut w = TypedBagWriter::create(&path, offline_options()).unwrap();
    let state = |id: u64, x: f64| TrackedState {
        id,
        class: ObjectClass::Car,
        bbox: Box3::new(Point3::new(x, 2.0, 0.0), Vector3::new(4.0, 1.8, 1.5), 0.3),
        velocity: Vector3::new(5.0, 0.0, 0.0),
        score: 0.9,
        pose_covariance: [0.0; 36],
        twist_covariance: [0.0; 36],
    };
    for k in 0..3i64 {
        let stamp = 1_000_000_000 + k * 100_000_000;
        let msg = tracked_objects_msg(
            stamp,
            "map",
            &[state(1, k as f64 * 0.5), state(2, f64::NAN)],
        );
        w.write("/tracks", stamp, &msg).unwrap();
    }
    w.finish().unwrap();
    path
}

fn render(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ppt"))
        .arg("render")
        .args(args)
        .output()
        .expect("run ppt render")
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "ppt render failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn failed(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "ppt render should have failed:\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn gif_of_the_sample_and_its_run_has_a_frame_per_track_stamp() {
    let dir = tempfile::tempdir().unwrap();
    let gif = dir.path().join("nested/scene.gif");
    // Track stamps every 0.1 s from the bag's start: 5.0 ... 6.9 s is 20 frames.
    let stdout = ok(&render(&[
        s(&sample()),
        s(run_bag()),
        "--out",
        s(&gif),
        "--from",
        "5",
        "--to",
        "6.95",
        "--size",
        "200",
    ]));
    assert!(
        stdout.contains("rendered 20 frames (200x200 px, 10 fps"),
        "{stdout}"
    );
    assert!(
        stdout.contains("0 objects skipped as non-finite or invalid"),
        "{stdout}"
    );
    for topic in [
        "/tf",
        "/detections/lidar_good",
        "/ground_truth",
        "/tracks",
        "/predictions",
    ] {
        assert!(stdout.contains(topic), "{topic} not drawn: {stdout}");
    }
    let mut decoder = gif::DecodeOptions::new()
        .read_info(std::fs::File::open(&gif).unwrap())
        .unwrap();
    assert_eq!((decoder.width(), decoder.height()), (200, 200));
    let mut frames = 0;
    while decoder.read_next_frame().unwrap().is_some() {
        frames += 1;
    }
    assert_eq!(frames, 20);
}

#[test]
fn png_range_writes_a_numbered_file_per_frame_or_the_file_for_one() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("f.png");
    let stdout = ok(&render(&[
        s(&sample()),
        s(run_bag()),
        "--out",
        s(&png),
        "--from",
        "1",
        "--to",
        "1.25",
        "--size",
        "160",
        "--follow-ego",
        "--topics",
        "/tf,/tracks,/detections",
    ]));
    assert!(stdout.contains("rendered 3 frames"), "{stdout}");
    assert!(stdout.contains("80 m around the ego"), "{stdout}");
    for i in 0..3 {
        let f = dir.path().join(format!("f_{i:06}.png"));
        let decoder = png::Decoder::new(std::fs::File::open(&f).unwrap());
        let info = decoder.read_info().unwrap();
        assert_eq!((info.info().width, info.info().height), (160, 160));
    }
    assert!(!png.exists() && !dir.path().join("f_000003.png").exists());
    let one = dir.path().join("one.png");
    let stdout = ok(&render(&[
        s(&sample()),
        "--out",
        s(&one),
        "--from",
        "3",
        "--to",
        "3",
        "--size",
        "64",
    ]));
    assert!(stdout.contains("rendered 1 frames"), "{stdout}");
    assert!(one.is_file() && !dir.path().join("one_000000.png").exists());
}

#[test]
fn missing_topics_tf_and_bags_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.gif");
    let err = failed(&render(&[
        s(&sample()),
        "--out",
        s(&out),
        "--topics",
        "/tracks",
    ]));
    assert!(
        err.contains("topic /tracks is in none of the bags")
            && err.contains("they have")
            && err.contains("/detections/lidar_good"),
        "{err}"
    );
    // A bag of tracks alone (no /tf), one of them NaN in every frame: following the ego needs
    // /tf, ...
    let tracks = tracks_only_bag(dir.path());
    let err = failed(&render(&[s(&tracks), "--out", s(&out), "--follow-ego"]));
    assert!(
        err.contains("no /tf") && err.contains("--follow-ego") && err.contains("/tracks ("),
        "{err}"
    );
    // ... and without it the tracks are drawn on their own, the NaN ones skipped and counted.
    let stdout = ok(&render(&[s(&tracks), "--out", s(&out), "--size", "64"]));
    assert!(
        stdout.contains("rendered 3 frames")
            && stdout.contains("3 objects skipped as non-finite or invalid"),
        "{stdout}"
    );
    let err = failed(&render(&["/no/such/bag", "--out", s(&out)]));
    assert!(err.contains("cannot read bag /no/such/bag"), "{err}");
    let err = failed(&render(&[
        s(&sample()),
        "--out",
        s(&dir.path().join("x.webm")),
    ]));
    assert!(
        err.contains(".png") && err.contains(".gif") && err.contains(".mp4"),
        "{err}"
    );
    let err = failed(&render(&[s(&sample()), "--out", s(&out), "--from", "30"]));
    assert!(err.contains("no frames between"), "{err}");
}

#[test]
fn mp4_through_ffmpeg_or_a_message_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let mp4 = dir.path().join("x.mp4");
    let bag = sample();
    let args = [s(&bag), "--out", s(&mp4), "--to", "0.45", "--size", "96"];
    // Without ffmpeg on the PATH: a clear error.
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .arg("render")
        .args(args)
        .env("PATH", dir.path())
        .output()
        .unwrap();
    let err = failed(&out);
    assert!(err.contains("needs ffmpeg on the PATH"), "{err}");
    let have_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !have_ffmpeg {
        eprintln!("SKIP: ffmpeg is not installed; the .mp4 output is not checked");
        return;
    }
    let stdout = ok(&render(&args));
    assert!(stdout.contains("rendered 5 frames"), "{stdout}");
    let bytes = std::fs::read(&mp4).unwrap();
    assert!(bytes.len() > 100 && &bytes[4..8] == b"ftyp", "not an MP4");
}
