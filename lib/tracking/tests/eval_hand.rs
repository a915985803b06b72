//! The KITTI protocol, sAMOTA/AMOTA threshold selection and HOTA on cases computed by hand.

use nalgebra::{Point3, Vector3};
use ppt_geometry::Box3;
use ppt_tracking::eval::{
    evaluate, kitti_clear, recall_thresholds, EvalConfig, EvalFrame, EvalGt, EvalTrack,
};

fn cube(x: f64) -> Box3 {
    Box3::new(Point3::new(x, 0.0, 0.0), Vector3::new(2.0, 2.0, 2.0), 0.0)
}

fn gt(id: i64, x: f64, ignore: bool) -> EvalGt {
    EvalGt {
        id,
        bbox: cube(x),
        bbox2d: [0.0, 0.0, 100.0, 100.0],
        ignore,
    }
}

fn trk(id: i64, x: f64, score: f64) -> EvalTrack {
    EvalTrack {
        id,
        bbox: cube(x),
        bbox2d: [500.0, 100.0, 600.0, 200.0],
        score,
    }
}

/// Four frames: A (id 1) at x=0, B (id 2) at x=10, an ignored Van (id 3) in frame 1.
fn hand_case() -> Vec<EvalFrame> {
    let dc = [400.0, 0.0, 800.0, 375.0];
    let mut in_dc = trk(5, 50.0, 0.4);
    in_dc.bbox2d = [450.0, 100.0, 550.0, 200.0]; // fully inside the DontCare region
    let mut far = trk(6, -30.0, 0.3);
    far.bbox2d = [0.0, 100.0, 50.0, 200.0];
    vec![
        EvalFrame {
            gt: vec![gt(1, 0.0, false), gt(2, 10.0, false)],
            tracks: vec![trk(1, 0.0, 0.9), trk(2, 10.5, 0.8)], // IoU 1 and 0.6
            dont_care: vec![],
        },
        EvalFrame {
            gt: vec![gt(1, 0.0, false), gt(2, 10.0, false), gt(3, 20.0, true)],
            tracks: vec![trk(1, 0.0, 0.9), trk(3, 10.0, 0.7), trk(4, 20.0, 0.5)],
            dont_care: vec![],
        },
        EvalFrame {
            gt: vec![gt(1, 0.0, false), gt(2, 10.0, false)],
            tracks: vec![trk(3, 10.0, 0.7), in_dc, far],
            dont_care: vec![dc],
        },
        EvalFrame {
            gt: vec![gt(1, 0.0, false), gt(2, 10.0, false)],
            tracks: vec![trk(1, 0.0, 0.9), trk(3, 10.0, 0.7)],
            dont_care: vec![dc],
        },
    ]
}

#[test]
fn clear_mot_by_hand() {
    let pass = kitti_clear(&[hand_case()], &EvalConfig::default(), f64::NEG_INFINITY);
    let c = pass.clear;
    // 8 scored GT (Van ignored), 7 TP, A missed in frame 2, track 6 the only FP (track 4 is on
    // the ignored Van, track 5 inside DontCare).
    assert_eq!((c.num_gt, c.tp, c.fn_, c.fp), (8, 7, 1, 1));
    // B: 2 -> 3 is one switch and one fragmentation; A: lost in frame 2, back in 3: a fragment.
    assert_eq!((c.id_switches, c.fragments), (1, 2));
    assert!((c.mota() - (1.0 - 3.0 / 8.0)).abs() < 1e-12);
    assert!((c.motp() - 6.6 / 7.0).abs() < 1e-9);
    assert_eq!(
        (c.mostly_tracked, c.partially_tracked, c.mostly_lost),
        (1, 1, 0)
    );
    assert!((c.recall() - 7.0 / 8.0).abs() < 1e-12);
    assert!((c.precision() - 7.0 / 8.0).abs() < 1e-12);
}

#[test]
fn samota_amota_and_best_threshold_by_hand() {
    let s = evaluate(&[hand_case()], &EvalConfig::default());
    // TP scores 0.9 x3, 0.8, 0.7 x3 with 8 GT: every score becomes a threshold, the first is
    // dropped: [0.9, 0.9, 0.8, 0.7, 0.7, 0.7] at recalls 0.025 ... 0.15.
    assert_eq!(s.num_thresholds, 6);
    // MOTA at 0.9: 1 - 5/8; at 0.8: 1 - 4/8; at 0.7: 1 - (1 FN + 1 IDSW)/8.
    let amota = (0.375 * 2.0 + 0.5 + 0.75 * 3.0) / 40.0;
    assert!((s.amota - amota).abs() < 1e-12, "{}", s.amota);
    // Each scaled MOTA clamps to 1 at such low recalls.
    assert!((s.samota - 6.0 / 40.0).abs() < 1e-12);
    // Track 3's mean of three 0.7 scores (not exactly 0.7 in floating point).
    assert!(
        (s.best_threshold - 0.7).abs() < 1e-12,
        "{}",
        s.best_threshold
    );
    assert!((s.clear.mota() - 0.75).abs() < 1e-12);
    assert!((s.clear_all.mota() - 0.625).abs() < 1e-12);
}

#[test]
fn recall_threshold_sampling() {
    let scores: Vec<f64> = (0..100).map(|i| 1.0 - i as f64 / 100.0).collect();
    let (th, rec) = recall_thresholds(&scores, 1000);
    let expect = [0.76, 0.51, 0.26, 0.01];
    assert_eq!(th.len(), 4);
    for (a, b) in th.iter().zip(expect) {
        assert!((a - b).abs() < 1e-12, "{th:?}");
    }
    for (k, r) in rec.iter().enumerate() {
        assert!((r - 0.025 * (k + 1) as f64).abs() < 1e-12);
    }
}

#[test]
fn hota_by_hand() {
    // One object, tracked perfectly but with the id changing halfway: DetA 1, AssA 1/2.
    let frames: Vec<EvalFrame> = (0..4)
        .map(|f| EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(if f < 2 { 10 } else { 11 }, 0.0, 1.0)],
            dont_care: vec![],
        })
        .collect();
    let s = evaluate(&[frames], &EvalConfig::default());
    assert!((s.hota.deta - 1.0).abs() < 1e-12);
    assert!((s.hota.assa - 0.5).abs() < 1e-12);
    assert!((s.hota.hota - 0.5f64.sqrt()).abs() < 1e-12);
    // Offset by 0.4 m: IoU 2/3, matched for alpha 0.05 ... 0.65 (13 of 19) only.
    let frames: Vec<EvalFrame> = (0..3)
        .map(|_| EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(7, 0.4, 1.0)],
            dont_care: vec![],
        })
        .collect();
    let s = evaluate(&[frames], &EvalConfig::default());
    assert!((s.hota.hota - 13.0 / 19.0).abs() < 1e-12, "{}", s.hota.hota);
}

#[test]
fn thresholds_apply_to_whole_tracks_by_their_mean_score() {
    // GT 1 seen twice; track 1 covers it with scores 0.9 then 0.1 (mean 0.5); track 2 is a
    // false positive scored 0.6 in both frames.
    let frames: Vec<EvalFrame> = [0.9, 0.1]
        .iter()
        .map(|&s| EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(1, 0.0, s), trk(2, 30.0, 0.6)],
            dont_care: vec![],
        })
        .collect();
    let cfg = EvalConfig::default();
    let all = kitti_clear(std::slice::from_ref(&frames), &cfg, f64::NEG_INFINITY);
    assert_eq!((all.clear.tp, all.clear.fp, all.clear.fn_), (2, 2, 0));
    // True positives are scored with their track's mean, not their own box score.
    assert_eq!(all.tp_scores, vec![0.5, 0.5]);
    // At 0.55 track 1 goes as a whole, its 0.9 box included (a per-box cut would keep it).
    let cut = kitti_clear(std::slice::from_ref(&frames), &cfg, 0.55);
    assert_eq!((cut.clear.tp, cut.clear.fp, cut.clear.fn_), (0, 2, 2));
    let kept = kitti_clear(std::slice::from_ref(&frames), &cfg, 0.5);
    assert_eq!((kept.clear.tp, kept.clear.fp, kept.clear.fn_), (2, 2, 0));
}
