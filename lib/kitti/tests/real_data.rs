//! Checks against the real KITTI data in `../shared/data/kitti`; skipped where it is absent. The
//! evaluation checks read `reference_eval/` there: outputs of AB3DMOT's own evaluator.

use std::path::PathBuf;

use ppt_kitti::devkit::{kitti_frames, KittiClass};
use ppt_kitti::{KittiRoot, KittiType};
use ppt_tracking::eval::{evaluate, EvalConfig, EvalRules, EvalSummary};

fn data_root() -> Option<KittiRoot> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti");
    if path.join("oxts").is_dir() {
        Some(KittiRoot::new(path))
    } else {
        eprintln!("SKIP: KITTI data not found at {}", path.display());
        None
    }
}

#[test]
fn sequence_0003_loads_with_consistent_ego_motion() {
    let Some(root) = data_root() else { return };
    let seq = root.load_sequence(3).unwrap();
    assert_eq!(seq.num_frames(), 144);
    assert!(seq.skipped.is_empty(), "{:?}", seq.skipped.first());
    assert!(seq.labels.is_some() && seq.pc3t.is_some());
    // Distance travelled between frames matches the oxts speed over 0.1 s. KITTI frames are not
    // perfectly periodic (some intervals measure 0.11 s), so each step may be up to 15% long, and
    // the mean ratio must be within 5% of one.
    let mut ratios = Vec::new();
    for f in 1..seq.num_frames() {
        let step = (seq.poses[f].translation.vector - seq.poses[f - 1].translation.vector).norm();
        let r = &seq.oxts[f - 1];
        let next = &seq.oxts[f];
        let speed = 0.5
            * ((r.vn.powi(2) + r.ve.powi(2)).sqrt() + (next.vn.powi(2) + next.ve.powi(2)).sqrt());
        let ratio = step / (speed * 0.1);
        assert!(
            (0.95..1.15).contains(&ratio),
            "frame {f}: moved {step} m at {speed} m/s"
        );
        ratios.push(ratio);
    }
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!((mean - 1.0).abs() < 0.05, "mean ratio {mean}");
    // The vehicle heads where it drives: base_link x is aligned with the displacement.
    let d = seq.poses[10].translation.vector - seq.poses[0].translation.vector;
    let heading = seq.poses[5].rotation * nalgebra::Vector3::x();
    assert!(d.normalize().dot(&heading) > 0.99);
}

#[test]
fn detections_land_on_labels_in_map_frame() {
    let Some(root) = data_root() else { return };
    let seq = root.load_sequence(3).unwrap();
    let labels = seq.labels.as_ref().unwrap();
    // For each labeled car of frame 0, the nearest PointRCNN car is within 1 m once both are in map.
    let to_map = |o: &ppt_kitti::KittiObject| {
        seq.calib
            .cam_box_to_base(&o.cam)
            .transformed(&seq.poses[o.frame as usize])
    };
    let mut matched = 0;
    for l_frame in 0..20 {
        let cars: Vec<_> = seq
            .detections
            .iter()
            .filter(|d| d.frame == l_frame && d.kind == KittiType::Car && d.score > Some(2.0))
            .map(to_map)
            .collect();
        for l in labels
            .iter()
            .filter(|l| l.frame == l_frame && matches!(l.kind, KittiType::Car) && l.cam.z < 40.0)
        {
            let g = to_map(l);
            let best = cars
                .iter()
                .map(|c| (c.center - g.center).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 1.0,
                "label {:?} has no detection within 1 m ({best})",
                l.track_id
            );
            matched += 1;
        }
    }
    assert!(matched >= 20, "{matched}");
}

#[test]
fn missing_calib_names_the_file() {
    let Some(root) = data_root() else { return };
    let err = root.load_sequence(99).unwrap_err().to_string();
    assert!(err.contains("calib/0099.txt"), "{err}");
}

/// One recall point of a `*_per_threshold.txt` table of the reference evaluator:
/// (threshold, recall, TP, FP, FN, IDS, FRAG, sMOTA, MOTP).
type RefPoint = (f64, f64, u64, u64, u64, u64, u64, f64, f64);

fn reference_points(path: &std::path::Path) -> Vec<RefPoint> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = Vec::new();
    let mut lines = text.lines();
    while let Some(l) = lines.next() {
        // The script centres the title in '=' signs, so their number varies.
        let Some(rest) = l
            .trim_start_matches('=')
            .strip_prefix("evaluation with confidence threshold ")
        else {
            continue;
        };
        let rest = rest.trim_end_matches('=');
        let (th, rec) = rest.split_once(", recall ").unwrap();
        lines.next(); // header
        let v: Vec<f64> = lines
            .next()
            .unwrap()
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        // sMOTA MOTA MOTP MT ML IDS FRAG F1 Prec Recall FAR TP FP FN
        out.push((
            th.parse().unwrap(),
            rec.parse().unwrap(),
            v[11] as u64,
            v[12] as u64,
            v[13] as u64,
            v[5] as u64,
            v[6] as u64,
            v[0],
            v[2],
        ));
    }
    out
}

/// The reference evaluator's result sets: (name, result folder, classes).
fn reference_sets(root: &KittiRoot) -> Vec<(&'static str, PathBuf, Vec<KittiClass>)> {
    vec![
        (
            "pc3t",
            root.path().join("tracks/pc3t/Car"),
            vec![KittiClass::Car],
        ),
        (
            "ours",
            root.path().join("reference_eval/results/ours"),
            vec![KittiClass::Car, KittiClass::Pedestrian],
        ),
    ]
}

/// `ppt eval tracking`'s KITTI path (labels and result files of the train sequences through
/// `kitti_frames`, then `evaluate`) on one result folder and class.
fn evaluate_kitti(
    root: &KittiRoot,
    tracks: &std::path::Path,
    class: KittiClass,
    rules: EvalRules,
) -> EvalSummary {
    let load = |p: PathBuf| ppt_kitti::parse_tracking_file(&p).unwrap().items;
    let frames: Vec<_> = [0u32, 2, 3, 4, 5, 7, 9, 11, 17, 20]
        .iter()
        .map(|s| {
            let name = format!("{s:04}.txt");
            let (g, t) = (
                load(root.path().join("labels").join(&name)),
                load(tracks.join(&name)),
            );
            let f = kitti_frames(&g, &t, class, rules);
            assert_eq!(f.dropped_tracks, 0, "{name}");
            f.frames
        })
        .collect();
    evaluate(
        &frames,
        &EvalConfig {
            rules,
            ..EvalConfig::default()
        },
    )
}

/// Under the reference rules (the default), `ppt eval tracking`'s KITTI path gives the figures
/// AB3DMOT's `evaluate.py` printed on the same files (`reference_eval/expected.json`) to 0.01 in
/// every column, and the same threshold, recall and counts at every recall point of its
/// per-threshold tables.
#[test]
fn reference_rules_reproduce_ab3dmot_evaluate_py() {
    let Some(root) = data_root() else { return };
    let dir = root.path().join("reference_eval");
    let Ok(text) = std::fs::read_to_string(dir.join("expected.json")) else {
        eprintln!("SKIP: {} not found", dir.join("expected.json").display());
        return;
    };
    assert_eq!(EvalConfig::default().rules, EvalRules::Reference);
    let expected: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut failures = Vec::new();
    for (set, tracks, classes) in reference_sets(&root) {
        for class in classes {
            let r = evaluate_kitti(&root, &tracks, class, EvalRules::Reference);
            let c = &r.clear;
            let ours = [
                ("sAMOTA", 100.0 * r.samota),
                ("AMOTA", 100.0 * r.amota),
                ("AMOTP", 100.0 * r.amotp),
                ("MOTA", 100.0 * c.mota()),
                ("MOTP", 100.0 * c.motp()),
                ("TP", c.tp as f64),
                ("FP", c.fp as f64),
                ("FN", c.fn_ as f64),
                ("IDS", c.id_switches as f64),
                ("FRAG", c.fragments as f64),
                ("MT", 100.0 * c.mostly_tracked_ratio()),
                ("ML", 100.0 * c.mostly_lost_ratio()),
            ];
            let name = format!("{set} {}", class.name());
            for (key, v) in ours {
                let want = expected[set][class.name()][key].as_f64().unwrap();
                eprintln!("{name} {key}: {v:.4} (reference {want})");
                // expected.json rounds to 0.01.
                if (v - want).abs() > 0.005 + 1e-9 {
                    failures.push(format!("{name} {key}: {v:.4}, reference {want}"));
                }
            }
            let table = dir.join(format!("{set}_{}_per_threshold.txt", class.name()));
            let points = reference_points(&table);
            if r.points.len() != points.len() {
                failures.push(format!(
                    "{name}: {} recall points, reference {}",
                    r.points.len(),
                    points.len()
                ));
            }
            for (p, q) in r.points.iter().zip(&points) {
                let c = &p.clear;
                let got = (c.tp, c.fp, c.fn_, c.id_switches, c.fragments);
                let want = (q.2, q.3, q.4, q.5, q.6);
                // The tables print thresholds and recalls with 6 decimals, sMOTA and MOTP with 4.
                if got != want
                    || (p.threshold - q.0).abs() > 6e-7
                    || (p.recall - q.1).abs() > 6e-7
                    || (p.smota - q.7).abs() > 6e-5
                    || (c.motp() - q.8).abs() > 6e-5
                {
                    failures.push(format!(
                        "{name} recall {:.3} threshold {:.6} (reference {:.6}): (TP, FP, FN, IDS, \
                         FRAG) {got:?}, reference {want:?}; sMOTA {:.4} / {:.4}, MOTP {:.4} / {:.4}",
                        p.recall,
                        p.threshold,
                        q.0,
                        p.smota,
                        q.7,
                        c.motp(),
                        q.8
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// The strict rules keep the figures `ppt eval tracking` printed before the reference rules
/// existed (project commit d1677c3, listed in `reference_eval/README.md`): sAMOTA, MOTA, FP, FN.
#[test]
fn strict_rules_keep_the_earlier_figures() {
    let Some(root) = data_root() else { return };
    if !root.path().join("reference_eval/results/ours").is_dir() {
        eprintln!(
            "SKIP: no reference_eval/results/ours in {}",
            root.path().display()
        );
        return;
    }
    let earlier = [
        ("pc3t", KittiClass::Car, 90.30, 86.94, 806, 1243),
        ("ours", KittiClass::Car, 92.55, 86.20, 624, 1541),
        ("ours", KittiClass::Pedestrian, 79.10, 74.51, 68, 269),
    ];
    let sets = reference_sets(&root);
    for (set, class, samota, mota, fp, fn_) in earlier {
        let tracks = &sets.iter().find(|s| s.0 == set).unwrap().1;
        let r = evaluate_kitti(&root, tracks, class, EvalRules::Strict);
        let got = (
            (10000.0 * r.samota).round() / 100.0,
            (10000.0 * r.clear.mota()).round() / 100.0,
            r.clear.fp,
            r.clear.fn_,
        );
        assert_eq!(got, (samota, mota, fp, fn_), "{set} {}", class.name());
    }
}
