//! The render check of issue #15 (known objects, known pixels) and the writers' outputs decoded
//! again.

use super::*;
use std::path::Path;

const CAR: Rgb = [30, 120, 255];
const MODE: Rgb = [200, 0, 0];

fn rgb(f: &Frame, x: u32, y: u32) -> Rgb {
    let p = f.pixel(x, y);
    [p[0], p[1], p[2]]
}

fn is_background(c: Rgb) -> bool {
    c == BACKGROUND || c == GRID
}

fn car(x: f64, y: f64) -> SceneBox {
    SceneBox {
        x,
        y,
        yaw: 0.0,
        length: 4.0,
        width: 2.0,
        colour: CAR,
        style: BoxStyle::Filled,
        label: None,
        velocity: None,
    }
}

#[test]
fn ego_is_at_the_centre_of_a_view_centred_on_it() {
    let ego = Ego {
        x: 12.5,
        y: -40.0,
        yaw: 0.7,
        length: 4.6,
        width: 1.9,
    };
    let scene = Scene {
        title: "ego".into(),
        ego: Some(ego),
        ..Scene::default()
    };
    let view = View::new((ego.x, ego.y), 40.0, 400);
    assert_eq!(view.to_pixel(ego.x, ego.y), (200.0, 200.0));
    let f = render(&scene, &view);
    assert_eq!((f.width, f.height, f.rgba.len()), (400, 400, 400 * 400 * 4));
    assert_eq!(f.skipped, 0);
    for (x, y) in [(199, 199), (200, 200), (199, 200), (200, 199)] {
        assert_eq!(rgb(&f, x, y), EGO_COLOUR, "pixel ({x}, {y})");
    }
    // 4 m away in any direction is beyond the ego (half-diagonal 2.5 m).
    for (x, y) in [(240, 200), (160, 200), (200, 240), (200, 160)] {
        assert!(is_background(rgb(&f, x, y)), "pixel ({x}, {y})");
    }
    // The title is drawn top-left in ink.
    let inked = (0..40).flat_map(|y| (0..120).map(move |x| (x, y)));
    assert!(inked.into_iter().any(|(x, y)| rgb(&f, x, y) == INK));
}

#[test]
fn car_box_is_drawn_where_the_car_is_and_nowhere_else() {
    // 10 px/m; the car's centre (30, 20) is at pixel (250, 200), its box 40 x 20 pixels.
    let scene = Scene {
        boxes: vec![car(30.0, 20.0)],
        ..Scene::default()
    };
    let view = View::new((25.0, 20.0), 40.0, 400);
    let f = render(&scene, &view);
    assert_eq!(view.to_pixel(30.0, 20.0), (250.0, 200.0));
    assert_eq!(rgb(&f, 240, 200), CAR, "inside, behind the centre");
    assert_eq!(rgb(&f, 250, 205), CAR, "inside, right of the centre");
    assert!(is_background(rgb(&f, 250, 215)), "1.5 m to the right");
    assert!(is_background(rgb(&f, 280, 200)), "3 m ahead");
    assert!(is_background(rgb(&f, 150, 200)), "the view's centre");
    // Every pixel of exactly the car's colour lies inside its box.
    let mut n = 0;
    for y in 0..400 {
        for x in 0..400 {
            if rgb(&f, x, y) == CAR {
                assert!(
                    (230..270).contains(&x) && (190..210).contains(&y),
                    "({x}, {y})"
                );
                n += 1;
            }
        }
    }
    assert!(n > 600, "{n} car pixels for an 800-pixel box");
}

#[test]
fn forecast_line_ends_where_the_mode_ends() {
    // East 10 m, then north 10 m: ends at (10, 10), pixel (300, 100).
    let mode = ScenePath {
        points: vec![(0.0, 0.0), (5.0, 0.0), (10.0, 0.0), (10.0, 10.0)],
        colour: MODE,
        alpha: 1.0,
        width_px: 3.0,
        label: Some("0.62".into()),
    };
    let scene = Scene {
        paths: vec![mode.clone()],
        ..Scene::default()
    };
    let view = View::new((0.0, 0.0), 40.0, 400);
    let f = render(&scene, &view);
    assert_eq!(view.to_pixel(10.0, 10.0), (300.0, 100.0));
    assert_eq!(rgb(&f, 300, 100), MODE, "the end");
    assert_eq!(rgb(&f, 250, 200), MODE, "on the first leg");
    assert_eq!(rgb(&f, 300, 150), MODE, "on the second leg");
    for (x, y) in [(300, 90), (300, 80), (310, 112), (290, 100)] {
        assert!(is_background(rgb(&f, x, y)), "beyond the end: ({x}, {y})");
    }
    // The label is drawn to the right of the end.
    assert!((300..340).any(|x| (92..108).any(|y| rgb(&f, x, y) == INK)));
    // Half the probability: a lighter line of the same hue, still not background.
    let faint = Scene {
        paths: vec![ScenePath {
            alpha: 0.5,
            label: None,
            ..mode
        }],
        ..Scene::default()
    };
    let g = render(&faint, &view);
    let c = rgb(&g, 250, 200);
    assert!(
        c[0] > 200 && c[1] > 100 && c[1] < 150 && c[1] == c[2],
        "{c:?}"
    );
}

#[test]
fn non_finite_objects_are_skipped_and_counted_never_drawn() {
    let view = View::new((0.0, 0.0), 40.0, 200);
    let empty = Scene {
        title: "t".into(),
        ..Scene::default()
    };
    let mut nan_velocity = car(0.0, 0.0);
    nan_velocity.velocity = Some((f64::NAN, 1.0));
    let mut negative = car(2.0, 2.0);
    negative.length = -1.0;
    let bad = Scene {
        title: "t".into(),
        ego: Some(Ego {
            x: 0.0,
            y: 0.0,
            yaw: f64::NAN,
            length: 4.0,
            width: 2.0,
        }),
        boxes: vec![car(f64::INFINITY, 0.0), nan_velocity, negative],
        paths: vec![
            ScenePath {
                points: vec![(0.0, 0.0), (f64::NAN, 3.0)],
                colour: MODE,
                alpha: 1.0,
                width_px: 2.0,
                label: Some("x".into()),
            },
            ScenePath {
                points: vec![(0.0, 0.0), (3.0, 3.0)],
                colour: MODE,
                alpha: f32::NAN,
                width_px: 2.0,
                label: None,
            },
        ],
    };
    let f = render(&bad, &view);
    assert_eq!(f.skipped, 6);
    let e = render(&empty, &view);
    assert_eq!(e.skipped, 0);
    assert!(f.rgba == e.rgba, "a skipped object left pixels behind");
    // fit ignores them too.
    let fitted = View::fit(&bad, 5.0);
    assert!(
        fitted.centre.0.is_finite() && fitted.extent_m < 20.0,
        "{fitted:?}"
    );
}

#[test]
fn far_huge_and_degenerate_input_neither_panics_nor_hangs() {
    let giant = SceneBox {
        length: 1e12,
        width: 1e12,
        yaw: 0.3,
        ..car(1e15, -1e15)
    };
    let scene = Scene {
        title: "\u{e9}t\u{e9} \u{1f697}".into(),
        ego: Some(Ego {
            x: 1e300,
            y: 1e300,
            yaw: 0.0,
            length: 1e300,
            width: 1e300,
        }),
        boxes: vec![
            giant,
            SceneBox {
                velocity: Some((1e200, -1e200)),
                label: Some("x".repeat(10_000)),
                ..car(0.0, 0.0)
            },
        ],
        paths: vec![ScenePath {
            points: vec![(-1e300, -1e300), (0.0, 0.0), (1e300, 1e300), (1.0, 1.0)],
            colour: MODE,
            alpha: 7.0,
            width_px: 1e9,
            label: Some("p".into()),
        }],
    };
    for view in [
        View::new((0.0, 0.0), 40.0, 64),
        View::new((f64::NAN, 0.0), f64::INFINITY, 0),
        View::new((0.0, 0.0), 1e-300, 32),
        View::new((0.0, 0.0), 1e300, 32),
    ] {
        let f = render(&scene, &view);
        assert_eq!(f.skipped, 0);
        assert_eq!(f.rgba.len(), f.width as usize * f.height as usize * 4);
    }
    assert_eq!(
        View::new((0.0, 0.0), -1.0, 0).sanitised(),
        View::new((0.0, 0.0), View::FALLBACK_EXTENT_M, 1)
    );
}

#[test]
fn fit_frames_every_object() {
    let scene = Scene {
        ego: Some(Ego {
            x: -30.0,
            y: 5.0,
            yaw: 0.0,
            length: 4.0,
            width: 2.0,
        }),
        boxes: vec![car(40.0, -12.0)],
        paths: vec![ScenePath {
            points: vec![(0.0, 0.0), (10.0, 60.0)],
            colour: MODE,
            alpha: 1.0,
            width_px: 2.0,
            label: None,
        }],
        ..Scene::default()
    };
    let v = View::fit(&scene, 2.0);
    assert_eq!(v.size_px, View::DEFAULT_SIZE_PX);
    for (x, y) in [(-32.0, 5.0), (42.0, -12.0), (10.0, 60.0)] {
        let (px, py) = v.to_pixel(x, y);
        let s = v.size_px as f32;
        assert!(
            (0.0..s).contains(&px) && (0.0..s).contains(&py),
            "({x}, {y})"
        );
    }
    let lone = View::fit(&Scene::default(), 1.0);
    assert_eq!(lone.extent_m, View::FALLBACK_EXTENT_M);
    let one = View::around([(3.0, 4.0)], 0.0, 100).unwrap();
    assert_eq!(
        (one.centre, one.extent_m),
        ((3.0, 4.0), View::MIN_FIT_EXTENT_M)
    );
}

/// Frames of a car driving east, `n` of them, 200 pixels.
fn drive(n: usize) -> Vec<Frame> {
    let view = View::new((0.0, 0.0), 40.0, 200);
    (0..n)
        .map(|i| {
            let scene = Scene {
                title: format!("frame {i}"),
                boxes: vec![car(-10.0 + 2.0 * i as f64, 0.0)],
                ..Scene::default()
            };
            render(&scene, &view)
        })
        .collect()
}

#[test]
fn png_output_decodes_one_file_per_frame_or_exactly_the_file_for_one() {
    let dir = tempfile::tempdir().unwrap();
    let frames = drive(3);
    let path = dir.path().join("scene.png");
    let mut sink = create_sink(&path, 200, 200, 10.0).unwrap();
    sink.push(&frames[0]).unwrap();
    sink.push_batch(&frames[1..]).unwrap();
    let out = sink.finish().unwrap();
    assert_eq!((out.kind, out.frames), (OutputKind::PngSequence, 3));
    let names: Vec<String> = out
        .files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        ["scene_000000.png", "scene_000001.png", "scene_000002.png"]
    );
    assert!(!path.exists());
    for (file, frame) in out.files.iter().zip(&frames) {
        let decoder = png::Decoder::new(std::fs::File::open(file).unwrap());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (200, 200));
        assert_eq!(&buf[..info.buffer_size()], frame.to_rgb().as_slice());
    }
    let single = dir.path().join("one.PNG");
    let mut sink = create_sink(&single, 200, 200, 10.0).unwrap();
    sink.push(&frames[1]).unwrap();
    let out = sink.finish().unwrap();
    assert_eq!(out.files, vec![single.clone()]);
    assert!(png::Decoder::new(std::fs::File::open(&single).unwrap())
        .read_info()
        .is_ok());
}

#[test]
fn gif_output_decodes_with_every_frame_at_the_right_size() {
    let dir = tempfile::tempdir().unwrap();
    let frames = drive(7);
    let path = dir.path().join("drive.gif");
    let mut sink = create_sink(&path, 200, 200, 10.0).unwrap();
    sink.push_batch(&frames[..3]).unwrap();
    sink.push(&frames[3]).unwrap();
    sink.push(&frames[3]).unwrap(); // unchanged: a one-pixel frame
    sink.push_batch(&frames[4..]).unwrap();
    let out = sink.finish().unwrap();
    assert_eq!((out.kind, out.frames), (OutputKind::Gif, 8));
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut decoder = opts.read_info(std::fs::File::open(&path).unwrap()).unwrap();
    assert_eq!((decoder.width(), decoder.height()), (200, 200));
    // Composite the frames: the last one shows the car at its last place (x = 2 m, pixel 110),
    // in the palette's nearest colour, and not at its first place.
    let mut canvas = vec![0u8; 200 * 200 * 4];
    let mut n = 0;
    while let Some(f) = decoder.read_next_frame().unwrap() {
        assert_eq!(f.delay, 10);
        for y in 0..f.height as usize {
            for x in 0..f.width as usize {
                let s = (y * f.width as usize + x) * 4;
                if f.buffer[s + 3] == 0 {
                    continue;
                }
                let d = ((y + f.top as usize) * 200 + x + f.left as usize) * 4;
                canvas[d..d + 4].copy_from_slice(&f.buffer[s..s + 4]);
            }
        }
        n += 1;
    }
    assert_eq!(n, 8);
    let at = |x: usize, y: usize| {
        let i = (y * 200 + x) * 4;
        [canvas[i], canvas[i + 1], canvas[i + 2]]
    };
    assert_eq!(
        at(110, 100),
        [51, 102, 255],
        "the car, nearest palette colour"
    );
    assert_eq!(at(52, 98), [255, 255, 255], "where the car was");
}

#[test]
fn unknown_extensions_and_bad_frames_are_errors() {
    let e = OutputKind::from_path(Path::new("out/x.webm")).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains(".png") && msg.contains(".gif") && msg.contains(".mp4"),
        "{msg}"
    );
    assert!(OutputKind::from_path(Path::new("noext")).is_err());
    assert!(create_sink(Path::new("x.gif"), 10, 10, 0.0).is_err());
    let dir = tempfile::tempdir().unwrap();
    let mut sink = create_sink(&dir.path().join("a.gif"), 100, 100, 5.0).unwrap();
    let err = sink.push(&drive(1)[0]).unwrap_err();
    assert!(matches!(err, RenderError::FrameSize { .. }), "{err}");
    let missing_dir = dir.path().join("no/such/dir/a.gif");
    let err = create_sink(&missing_dir, 100, 100, 5.0).err().unwrap();
    assert!(err.to_string().contains("no/such/dir"), "{err}");
}

#[test]
fn mp4_through_ffmpeg_where_it_is_installed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.mp4");
    let frames = drive(4);
    let mut sink = match create_sink(&path, 200, 200, 10.0) {
        Err(e @ RenderError::FfmpegMissing { .. }) => {
            eprintln!("skipped: {e}");
            assert!(e.to_string().contains("ffmpeg"));
            return;
        }
        other => other.unwrap(),
    };
    sink.push_batch(&frames).unwrap();
    let out = sink.finish().unwrap();
    assert_eq!((out.kind, out.frames), (OutputKind::Mp4, 4));
    let bytes = std::fs::read(&path).unwrap();
    assert!(bytes.len() > 100 && &bytes[4..8] == b"ftyp", "not an MP4");
}

#[test]
fn legend_is_drawn_top_right() {
    let mut f = render(&Scene::default(), &View::new((0.0, 0.0), 40.0, 400));
    let before = f.clone();
    f.draw_legend(&[
        LegendEntry {
            label: "/detections/lidar_good".into(),
            colour: [20, 150, 50],
            mark: LegendMark::Box(BoxStyle::Outline),
        },
        LegendEntry {
            label: "tracks".into(),
            colour: CAR,
            mark: LegendMark::Box(BoxStyle::Filled),
        },
    ]);
    let region = |c: Rgb| (0..60).any(|y| (200..400).any(|x| rgb(&f, x, y) == c));
    assert!(region([20, 150, 50]) && region(CAR) && region(INK));
    // Nothing outside the top-right corner changed.
    for y in 100..400 {
        for x in 0..400 {
            assert_eq!(f.pixel(x, y), before.pixel(x, y));
        }
    }
    let mut empty = Frame {
        width: 3,
        height: 3,
        rgba: vec![],
        skipped: 0,
    };
    empty.draw_legend(&[LegendEntry {
        label: "x".into(),
        colour: CAR,
        mark: LegendMark::Line,
    }]);
}

/// Boxes, paths and labels at every size and zoom, straddling the borders: tiny-skia's debug
/// assertions (hairlines, anti-aliased rectangles) must never fire.
#[test]
fn dense_scenes_at_many_sizes_and_zooms_draw_without_tripping_tiny_skia() {
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut scene = Scene {
        title: "stress\nsecond line".into(),
        ego: Some(Ego {
            x: 0.3,
            y: -0.2,
            yaw: 1.0,
            length: 4.6,
            width: 1.9,
        }),
        ..Scene::default()
    };
    for i in 0..120 {
        let style = [BoxStyle::Filled, BoxStyle::Outline, BoxStyle::Dashed][i % 3];
        scene.boxes.push(SceneBox {
            x: rnd() * 120.0 - 60.0,
            y: rnd() * 120.0 - 60.0,
            yaw: rnd() * 7.0,
            length: 0.3 + rnd() * 6.0,
            width: 0.3 + rnd() * 2.5,
            colour: CAR,
            style,
            label: Some(format!("{i} 0.{i}")),
            velocity: Some((rnd() * 30.0 - 15.0, rnd() * 30.0 - 15.0)),
        });
        let (x, y) = (rnd() * 120.0 - 60.0, rnd() * 120.0 - 60.0);
        scene.paths.push(ScenePath {
            points: (0..30)
                .map(|k| (x + k as f64 * rnd(), y + k as f64 * (rnd() - 0.5)))
                .collect(),
            colour: MODE,
            alpha: rnd() as f32,
            width_px: 0.2 + 4.0 * rnd() as f32,
            label: Some("0.5".into()),
        });
    }
    for size in [16, 33, 100, 257, 333, 801] {
        for extent in [0.7, 3.3, 17.0, 63.0, 250.0, 4000.0] {
            let mut f = render(&scene, &View::new((0.1, 0.2), extent, size));
            f.draw_legend(&[LegendEntry {
                label: "legend".into(),
                colour: CAR,
                mark: LegendMark::Box(BoxStyle::Dashed),
            }]);
            assert_eq!(f.skipped, 0);
        }
    }
}
