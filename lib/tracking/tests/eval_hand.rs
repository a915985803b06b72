//! The KITTI protocol, sAMOTA/AMOTA threshold selection and HOTA on cases computed by hand, under
//! the strict rules and under the reference rules (AB3DMOT's `evaluate.py`), with one case per
//! behaviour in which the two differ.

use nalgebra::{Point3, Vector3};
use ppt_geometry::Box3;
use ppt_tracking::eval::{
    evaluate, kitti_clear, recall_thresholds, EvalConfig, EvalFrame, EvalGt, EvalRules, EvalTrack,
};

fn strict() -> EvalConfig {
    EvalConfig {
        rules: EvalRules::Strict,
        ..EvalConfig::default()
    }
}

fn reference() -> EvalConfig {
    EvalConfig {
        rules: EvalRules::Reference,
        ..EvalConfig::default()
    }
}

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
    let pass = kitti_clear(&[hand_case()], &strict(), f64::NEG_INFINITY);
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
    assert_eq!(c.ignored_matches, 1);

    // Reference rules: the match of track 4 to the ignored Van counts in TP (8) and MOTP
    // ((6.6 + 1) / 8), recall 8 / 9 and precision 8 / 9; MOTA and the rest are the same.
    let pass = kitti_clear(&[hand_case()], &reference(), f64::NEG_INFINITY);
    let r = pass.clear;
    assert_eq!(
        (r.num_gt, r.tp, r.fn_, r.fp, r.ignored_matches),
        (8, 8, 1, 1, 1)
    );
    assert_eq!((r.id_switches, r.fragments), (1, 2));
    assert!((r.mota() - (1.0 - 3.0 / 8.0)).abs() < 1e-12);
    assert!((r.motp() - 7.6 / 8.0).abs() < 1e-9, "{}", r.motp());
    assert!((r.recall() - 8.0 / 9.0).abs() < 1e-12);
    assert!((r.precision() - 8.0 / 9.0).abs() < 1e-12);
    // HOTA's objects are the same under both rule sets.
    assert_eq!(
        pass.kept,
        kitti_clear(&[hand_case()], &strict(), f64::NEG_INFINITY).kept
    );
}

#[test]
fn samota_amota_and_best_threshold_by_hand() {
    let s = evaluate(&[hand_case()], &strict());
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

    // Reference rules: the Van's match adds track 4's 0.5 to the scores and one object to the
    // total: 8 scores over 9 give [0.9, 0.9, 0.8, 0.7, 0.7, 0.7, 0.5] once the first is
    // dropped, 7 points. At 0.5 track 4 comes in on the Van, which is no error: MOTA 0.75 again.
    let r = evaluate(&[hand_case()], &reference());
    assert_eq!(r.rules, EvalRules::Reference);
    assert_eq!(r.num_thresholds, 7);
    assert!((r.amota - (0.375 * 2.0 + 0.5 + 0.75 * 4.0) / 40.0).abs() < 1e-12);
    assert!((r.samota - 7.0 / 40.0).abs() < 1e-12);
    assert!((r.best_threshold - 0.7).abs() < 1e-12);
    assert!((r.clear.mota() - 0.75).abs() < 1e-12);
    let last = r.points.last().unwrap();
    assert_eq!((last.threshold, last.clear.tp, last.clear.fp), (0.5, 8, 0));
}

/// Reference rule 1: the recall thresholds come from every match, matches to ignored ground truth
/// included, over a total that counts them.
#[test]
fn reference_thresholds_count_matches_to_ignored_ground_truth() {
    // Two frames with a scored car A (track 1, score 0.9) and an ignored Van V (track 2, 0.8),
    // both tracked exactly.
    let frames: Vec<EvalFrame> = (0..2)
        .map(|_| EvalFrame {
            gt: vec![gt(1, 0.0, false), gt(2, 10.0, true)],
            tracks: vec![trk(1, 0.0, 0.9), trk(2, 10.0, 0.8)],
            dont_care: vec![],
        })
        .collect();
    // Strict: scores [0.9, 0.9] over 2 objects; the first threshold is dropped, one is left
    // (0.9, recall 1/40) where MOTA is 1: sAMOTA 1/40.
    let s = evaluate(std::slice::from_ref(&frames), &strict());
    assert_eq!(s.num_thresholds, 1);
    assert!((s.samota - 1.0 / 40.0).abs() < 1e-12, "{}", s.samota);
    // Reference: scores [0.9, 0.8, 0.9, 0.8] over 2 + 2 objects: thresholds 0.9, 0.8, 0.8 at
    // recalls 1/40, 2/40, 3/40. At each, MOTA is 1 (the Van's track is never an error): sAMOTA
    // 3/40, with 2 scored objects only.
    let r = evaluate(std::slice::from_ref(&frames), &reference());
    assert_eq!(r.num_thresholds, 3);
    let th: Vec<f64> = r.points.iter().map(|p| p.threshold).collect();
    assert_eq!(th, [0.9, 0.8, 0.8]);
    assert!((r.samota - 3.0 / 40.0).abs() < 1e-12, "{}", r.samota);
    assert_eq!(r.clear.num_gt, 2);
}

/// Reference rule 2: later passes average the track means the previous pass wrote into the boxes,
/// so a track can fall below the threshold its own mean set.
#[test]
fn reference_passes_reaverage_track_means() {
    // One object over 7 frames, tracked exactly by track 1 with score 0.17 throughout.
    let frames: Vec<EvalFrame> = (0..7)
        .map(|_| EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(1, 0.0, 0.17)],
            dont_care: vec![],
        })
        .collect();
    // Seven 0.17 summed left to right and divided by 7 give m1 = 0.16999999999999998; seven m1
    // give m2 = 0.16999999999999996 < m1, and m2 is a fixed point.
    let m1 = (0..7).fold(0.0, |a: f64, _| a + 0.17) / 7.0;
    let m2 = (0..7).fold(0.0, |a: f64, _| a + m1) / 7.0;
    assert!(m2 < m1 && (0..7).fold(0.0, |a: f64, _| a + m2) / 7.0 == m2);
    // Both: 7 true positives scored m1 over 7 objects: 6 thresholds, all m1, at recalls 1/40 ...
    // 6/40. Strict: the track is kept at each (MOTA 1, sMOTA 1): sAMOTA = AMOTA = 6/40.
    let s = evaluate(std::slice::from_ref(&frames), &strict());
    assert_eq!(s.num_thresholds, 6);
    assert!((s.samota - 6.0 / 40.0).abs() < 1e-12 && (s.amota - 6.0 / 40.0).abs() < 1e-12);
    assert_eq!(s.best_threshold, m1);
    // Reference: from the second pass on the track's mean is m2 < m1, so every recall point
    // drops it: 7 misses, MOTA 0, sMOTA 1 - (7 - (1 - r) 7) / (7 r) = 0. No point reaches a
    // positive MOTA, so the final pass keeps every track (threshold -10000): MOTA 1.
    let r = evaluate(std::slice::from_ref(&frames), &reference());
    assert_eq!(r.num_thresholds, 6);
    assert!(r
        .points
        .iter()
        .all(|p| p.threshold == m1 && p.clear.fn_ == 7));
    assert!(r.samota.abs() < 1e-12 && r.amota.abs() < 1e-12, "{r:?}");
    assert_eq!(r.best_threshold, -10000.0);
    assert!((r.clear.mota() - 1.0).abs() < 1e-12);
}

/// Reference rule 2, the box flags: a box matched in an earlier pass is not ignored for its
/// height (or a DontCare region) when a later pass leaves it unmatched.
#[test]
fn reference_passes_keep_a_box_once_matched_out_of_the_ignore_rules() {
    // Object G at x = 0 in frames 0-2. Track 2 (score 0.9) covers it in all three frames, in
    // frame 0 with a box 0.5 m off (IoU 0.6) and 20 px tall in the image; track 1 (score 0.5)
    // covers it exactly in frame 0 only.
    let mut small = trk(2, 0.5, 0.9);
    small.bbox2d = [500.0, 100.0, 560.0, 120.0];
    let frames = vec![
        EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(1, 0.0, 0.5), small],
            dont_care: vec![],
        },
        EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(2, 0.0, 0.9)],
            dont_care: vec![],
        },
        EvalFrame {
            gt: vec![gt(1, 0.0, false)],
            tracks: vec![trk(2, 0.0, 0.9)],
            dont_care: vec![],
        },
    ];
    // First pass: track 1 takes G in frame 0, the small box is unmatched and ignored; scores
    // [0.5, 0.9, 0.9] over 3 give thresholds 0.9 and 0.5 (recalls 1/40, 2/40). At 0.9 track 1
    // is dropped and the small box takes G. At 0.5 track 1 is back and takes G again (one
    // switch, 1 -> 2, under both rule sets).
    for (cfg, fp) in [(strict(), 0), (reference(), 1)] {
        let e = evaluate(std::slice::from_ref(&frames), &cfg);
        let th: Vec<f64> = e.points.iter().map(|p| p.threshold).collect();
        assert_eq!(th, [0.9, 0.5]);
        let at_05 = &e.points[1].clear;
        // Strict: the small box, unmatched, is ignored. Reference: matched at 0.9, it is a
        // false positive at 0.5.
        assert_eq!(
            (at_05.tp, at_05.id_switches, at_05.fp),
            (3, 1, fp),
            "{:?}",
            cfg.rules
        );
    }
}

/// Reference rule 4: MOTP averages the overlap of every match, ignored ones included.
#[test]
fn reference_motp_averages_matches_to_ignored_ground_truth() {
    // Scored car A matched with IoU 0.6 (box 0.5 m off), ignored Van V matched with IoU 1.
    let frames = vec![EvalFrame {
        gt: vec![gt(1, 0.0, false), gt(2, 10.0, true)],
        tracks: vec![trk(1, 0.5, 0.9), trk(2, 10.0, 0.9)],
        dont_care: vec![],
    }];
    // Strict: MOTP = 0.6 over TP 1. Reference: (0.6 + 1) / 2 = 0.8 over TP 2. MOTA 1 for both.
    for (cfg, tp, motp) in [(strict(), 1, 0.6), (reference(), 2, 0.8)] {
        let c = kitti_clear(std::slice::from_ref(&frames), &cfg, f64::NEG_INFINITY).clear;
        assert_eq!((c.tp, c.fp, c.fn_, c.ignored_matches), (tp, 0, 0, 1));
        assert!(
            (c.motp() - motp).abs() < 1e-9,
            "{:?}: {}",
            cfg.rules,
            c.motp()
        );
        assert!((c.mota() - 1.0).abs() < 1e-12);
    }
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
    // The same under both rule sets (nothing is ignored, and 0.9 + 0.1 = 1.0 halves exactly).
    for cfg in [strict(), reference()] {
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
}
