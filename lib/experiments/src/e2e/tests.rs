//! Hand-computed mAP_f cases; the av2 agreement test lives in `tests/experiments_av2.rs`.

use super::*;

fn still(at: [f64; 2], n: usize) -> Vec<[f64; 2]> {
    vec![at; n]
}

fn pred(at: [f64; 2], modes: Vec<Vec<[f64; 2]>>, score: f64) -> PredAgent {
    let k = modes.len();
    PredAgent {
        category: "PEDESTRIAN".into(),
        current: at,
        mode_scores: (0..k).map(|i| 1.0 - i as f64 * 0.1).collect(),
        modes,
        score,
    }
}

fn frame(gt: Vec<GtAgent>, preds: Vec<PredAgent>) -> E2eFrame {
    E2eFrame {
        log: "log".into(),
        stamp_ns: 0,
        ego: [0.0, 0.0],
        gt,
        preds,
    }
}

fn static_gt() -> GtAgent {
    GtAgent {
        category: "PEDESTRIAN".into(),
        current: [0.0, 0.0],
        future: still([0.0, 0.0], 6),
    }
}

#[test]
fn one_true_positive_then_one_false_positive() {
    let f = frame(
        vec![static_gt()],
        vec![
            pred([0.3, 0.0], vec![still([0.3, 0.0], 6)], 0.9),
            pred([3.0, 0.0], vec![still([3.0, 0.0], 6)], 0.5),
        ],
    );
    let cfg = E2eConfig {
        top_k: 1,
        ..Default::default()
    };
    let r = evaluate(&[f], &cfg).unwrap();
    let c = r.cell("PEDESTRIAN", Profile::Static).unwrap();
    // Ranked [TP, FP] with one positive: precision 1 below recall 1, 0.5 at recall 1.
    let ap = 100.5 / 101.0;
    for a in &c.ap {
        assert!((a - ap).abs() < 1e-12, "{:?}", c.ap);
    }
    assert!((c.ade - 0.3).abs() < 1e-12 && (c.fde - 0.3).abs() < 1e-12);
    assert!(r
        .cell("PEDESTRIAN", Profile::Linear)
        .unwrap()
        .map_f
        .is_nan());
    assert!((r.mean_map_f - ap).abs() < 1e-12);
}

#[test]
fn top_k_takes_the_lowest_ade_mode_not_the_best_endpoint() {
    // GT walks +x at 1 m per step (linear). Mode 0: exact except a 2.5 m miss at the end
    // (ADE 2.5 / 6); mode 1: 1.1 m off at every step (ADE = FDE = 1.1). av2 keeps mode 0, whose
    // end misses `threshold + 0.8 m` at 0.5 and 1 m but not at 2 and 4 m; mode 1 would have
    // been a true positive at 1 m already.
    let future: Vec<[f64; 2]> = (1..=6).map(|k| [k as f64, 0.0]).collect();
    let mut m0 = future.clone();
    m0[5] = [6.0, 2.5];
    let m1: Vec<[f64; 2]> = future.iter().map(|p| [p[0], 1.1]).collect();
    let gt = GtAgent {
        category: "PEDESTRIAN".into(),
        current: [0.0, 0.0],
        future,
    };
    let f = frame(vec![gt], vec![pred([0.0, 0.0], vec![m0, m1], 1.0)]);
    let r = evaluate(&[f], &E2eConfig::default()).unwrap();
    let c = r.cell("PEDESTRIAN", Profile::Linear).unwrap();
    assert_eq!(c.ap, vec![0.0, 0.0, 1.0, 1.0]);
    assert!((c.map_f - 0.5).abs() < 1e-12);
    assert!((c.ade - 2.5 / 6.0).abs() < 1e-12 && (c.fde - 2.5).abs() < 1e-12);
}

#[test]
fn no_true_positive_at_the_ade_threshold_reports_the_cap() {
    let future: Vec<[f64; 2]> = (1..=6).map(|k| [k as f64, 0.0]).collect();
    let mut m0 = future.clone();
    m0[5] = [6.0, 3.0]; // 3 m off: beyond 2 m + 0.8 m, within 4 m + 0.8 m
    let gt = GtAgent {
        category: "PEDESTRIAN".into(),
        current: [0.0, 0.0],
        future,
    };
    let f = frame(vec![gt], vec![pred([0.0, 0.0], vec![m0], 1.0)]);
    let r = evaluate(&[f], &E2eConfig::default()).unwrap();
    let c = r.cell("PEDESTRIAN", Profile::Linear).unwrap();
    assert_eq!(c.ap, vec![0.0, 0.0, 0.0, 1.0]);
    assert_eq!((c.ade, c.fde), (MAX_DISPLACEMENT_M, MAX_DISPLACEMENT_M));
}

#[test]
fn matching_is_greedy_by_score_and_out_of_range_is_dropped() {
    // Two GT at x=0 and x=1.2 and one out of range; forecasts are matched best score first.
    let gt_a = static_gt();
    let gt_b = GtAgent {
        current: [1.2, 0.0],
        future: still([1.2, 0.0], 6),
        ..static_gt()
    };
    let far = GtAgent {
        current: [60.0, 0.0],
        future: still([60.0, 0.0], 6),
        ..static_gt()
    };
    // p1 (0.9) at 0.8: 0.8 from a, 0.4 from b -> takes b. p2 (0.8) at 0.1 -> a.
    let f = frame(
        vec![gt_a, gt_b, far],
        vec![
            pred([0.1, 0.0], vec![still([0.1, 0.0], 6)], 0.8),
            pred([0.8, 0.0], vec![still([0.8, 0.0], 6)], 0.9),
        ],
    );
    let r = evaluate(&[f], &E2eConfig::default()).unwrap();
    let c = r.cell("PEDESTRIAN", Profile::Static).unwrap();
    // The agent at 60 m is beyond 50 m: two positives, both found.
    assert_eq!(c.num_gt, 2);
    assert_eq!(c.ap, vec![1.0; 4]);
    assert!((c.ade - 0.25).abs() < 1e-12); // (0.4 + 0.1) / 2
}

#[test]
fn bad_input_is_an_error() {
    let f = frame(
        vec![static_gt()],
        vec![pred([0.0, 0.0], vec![still([0.0, 0.0], 3)], 1.0)],
    );
    assert!(evaluate(&[f], &E2eConfig::default()).is_err());
}
