//! `ppt track --kitti` then `ppt eval tracking` on KITTI train sequences 0000, 0005 (Car) and
//! 0017 (Pedestrian) with PointRCNN detections: the metrics (strict evaluation rules) stay above
//! floors a little below what the default configuration with the pointrcnn_kitti profile gives
//! (the `--kitti` defaults). Also `ppt eval tracking` on bags: a `ppt sim`
//! ground truth against itself, and against a copy perturbed in known ways; its
//! `/ground_truth/visibility` read back, and ground truth the ego could not see left unscored.
//! And `ppt eval tracking` on the fixed result files of `reference_eval/` against what AB3DMOT's
//! own `evaluate.py` printed on them.

use crate::common;

use std::path::Path;

use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::ppt_msgs::GroundTruthVisibility;
use ppt_msgs::{cdr, RosMessage};
use ppt_rosbag::{BagReader, BagWriter, TopicInfo, WriterOptions};

/// (sAMOTA, MOTA, MOTP, FP, FN, IDS) of one class in an `--json` output.
fn metrics(v: &serde_json::Value, class: &str) -> (f64, f64, f64, u64, u64, u64) {
    let r = &v[class];
    let c = &r["clear"];
    let n = |k: &str| c[k].as_u64().unwrap();
    let n_gt = n("num_gt") as f64;
    let mota = 1.0 - (n("fn_") + n("fp") + n("id_switches")) as f64 / n_gt;
    let motp = c["similarity_sum"].as_f64().unwrap() / n("tp") as f64;
    (
        r["samota"].as_f64().unwrap(),
        mota,
        motp,
        n("fp"),
        n("fn_"),
        n("id_switches"),
    )
}

fn eval_json(args: &[&str], json: &Path) -> serde_json::Value {
    let mut all = vec!["eval", "tracking", "--json", json.to_str().unwrap()];
    all.extend_from_slice(args);
    let out = common::ppt(&all);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("sAMOTA"), "{table}");
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

#[test]
fn ab3dmot_on_kitti_train_sequences_keeps_its_quality() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let tracks = out.path().join("tracks");
    let data = data.to_str().unwrap();
    let seqs = "0,5,17";
    common::ppt(&[
        "track",
        "--kitti",
        data,
        "--seqs",
        seqs,
        "--kitti-out",
        tracks.to_str().unwrap(),
    ]);
    assert!(tracks.join("0000.txt").exists() && tracks.join("0017.txt").exists());
    let v = eval_json(
        &[
            "--data",
            data,
            "--tracks",
            tracks.to_str().unwrap(),
            "--seqs",
            seqs,
            // The floors were measured under the strict rules (AB3DMOT's evaluate.py, the
            // reference default, is not what they were set against).
            "--rules",
            "strict",
        ],
        &out.path().join("eval.json"),
    );
    let n_gt = |class: &str| v[class]["clear"]["num_gt"].as_u64().unwrap();
    assert!(n_gt("car") > 1000 && n_gt("pedestrian") > 500, "{v}");
    let (samota, mota, motp, ..) = metrics(&v, "car");
    eprintln!("car sAMOTA {samota:.4} MOTA {mota:.4} MOTP {motp:.4}");
    assert!(samota >= 0.89, "car sAMOTA {samota}");
    assert!(mota >= 0.82, "car MOTA {mota}");
    assert!(motp >= 0.76, "car MOTP {motp}");
    let (samota, mota, motp, ..) = metrics(&v, "pedestrian");
    eprintln!("pedestrian sAMOTA {samota:.4} MOTA {mota:.4} MOTP {motp:.4}");
    assert!(samota >= 0.93, "pedestrian sAMOTA {samota}");
    assert!(mota >= 0.87, "pedestrian MOTA {mota}");
    assert!(motp >= 0.50, "pedestrian MOTP {motp}");

    // The same results as a pretraining dataset, back in the map frame: every track of the
    // result files of the three sequences, under the given source name.
    let ds = out.path().join("dataset");
    common::ppt(&[
        "dataset",
        "from-kitti",
        "--root",
        data,
        "--source",
        "results",
        "--results",
        tracks.to_str().unwrap(),
        "--name",
        "ab3dmot",
        "--sequences",
        seqs,
        "--out",
        ds.to_str().unwrap(),
    ]);
    let (manifest, table) = ppt_dataset::read_dataset(&ds).unwrap();
    assert_eq!(manifest.provenance.tracker, "ab3dmot");
    let logs: std::collections::BTreeSet<&str> =
        table.tracks.iter().map(|t| t.log.as_str()).collect();
    assert_eq!(logs, ["0000", "0005", "0017"].into());
    assert!(table.tracks.iter().all(|t| t.source == "ab3dmot"));
    let ids_in_files: std::collections::BTreeSet<String> = ["0000", "0005", "0017"]
        .iter()
        .flat_map(|s| {
            let text = std::fs::read_to_string(tracks.join(format!("{s}.txt"))).unwrap();
            text.lines()
                .filter_map(|l| l.split_whitespace().nth(1).map(|id| format!("{s}/{id}")))
                .collect::<Vec<_>>()
        })
        .collect();
    let ids_in_table: std::collections::BTreeSet<String> = table
        .tracks
        .iter()
        .map(|t| format!("{}/{}", t.log, t.track_id))
        .collect();
    // Cleaning cuts tracks at impossible jumps (later pieces get fresh ids) and drops one-state
    // pieces (one-hit tracks), so most, not all, result tracks keep their id.
    let kept = ids_in_table.intersection(&ids_in_files).count();
    assert!(
        kept * 2 >= ids_in_files.len(),
        "{kept} of {} result tracks in the dataset",
        ids_in_files.len()
    );
}

/// What the perturbation did to the car ground truth: (boxes moved away, identity switches).
#[derive(Debug, Default)]
struct Perturbed {
    moved: u64,
    switched: u64,
}

#[test]
fn bag_mode_kitti_out_gives_the_kitti_mode_results() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = |p: &str| dir.path().join(p).to_str().unwrap().to_string();
    let data = data.to_str().unwrap();
    common::ppt(&[
        "import",
        "kitti",
        "--data",
        data,
        "--seq",
        "0,5",
        "--out",
        &path("bags"),
    ]);
    // The imported bags carry PointRCNN's raw logits: the same detector profile as --kitti.
    common::ppt(&[
        "track",
        "--all",
        &path("bags/kitti_0000"),
        &path("bags/kitti_0005"),
        "--out",
        &path("tracked"),
        "--kitti-out",
        &path("from_bags"),
        "--detector",
        "pointrcnn_kitti",
    ]);
    common::ppt(&[
        "track",
        "--kitti",
        data,
        "--seqs",
        "0,5",
        "--kitti-out",
        &path("from_kitti"),
    ]);
    // Line for line the same objects; scores went through the message's f32.
    for seq in ["0000", "0005"] {
        let read = |d: &str| std::fs::read_to_string(dir.path().join(d).join(format!("{seq}.txt")));
        let (bag, kitti) = (read("from_bags").unwrap(), read("from_kitti").unwrap());
        assert!(kitti.lines().count() > 1000, "{seq}");
        assert_eq!(bag.lines().count(), kitti.lines().count(), "{seq}");
        for (a, b) in bag.lines().zip(kitti.lines()) {
            let (a, b): (Vec<&str>, Vec<&str>) = (a.split(' ').collect(), b.split(' ').collect());
            assert_eq!(a[..3], b[..3], "{seq}: {a:?} vs {b:?}");
            for (x, y) in a[3..].iter().zip(&b[3..]) {
                let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
                assert!(
                    (x - y).abs() <= 1e-5 * y.abs().max(1.0),
                    "{seq}: {a:?} vs {b:?}"
                );
            }
        }
    }

    // Bags without a camera, or whose name carries no sequence number, are refused clearly.
    let sample = common::workspace_root().join("bags/sample_urban");
    let fail = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = fail(&[
        "track",
        sample.to_str().unwrap(),
        "--out",
        &path("t1"),
        "--kitti-out",
        &path("k1"),
    ]);
    assert!(err.contains("/camera_info"), "{err}");
    std::fs::rename(
        dir.path().join("bags/kitti_0000"),
        dir.path().join("bags/kitti"),
    )
    .unwrap();
    let err = fail(&[
        "track",
        &path("bags/kitti"),
        "--out",
        &path("t2"),
        "--kitti-out",
        &path("k2"),
    ]);
    assert!(err.contains("does not end"), "{err}");
    let err = fail(&[
        "track",
        "--all",
        &path("bags/kitti_0005"),
        &path("bags/kitti_0005"),
        "--out",
        &path("t3"),
        "--kitti-out",
        &path("k3"),
    ]);
    assert!(err.contains("same KITTI result file"), "{err}");
}

/// Copies `/ground_truth` of `src` to `/tracks` of a new bag `dst`: every 10th frame, cars with
/// an id divisible by 3 are lifted 10 m (a miss and a false positive each); from frame 15 on,
/// cars with `id % 4 == 1` get a new id. The devkit counts that as a switch where the object's
/// last appearance before frame 15 and its first one after were both matched (not lifted).
fn perturbed_copy(src: &Path, dst: &Path) -> Perturbed {
    let car = ppt_geometry::ObjectClass::Car.label();
    let reader = BagReader::open(src).unwrap();
    let mut writer = BagWriter::create(dst, WriterOptions::default()).unwrap();
    let mut info = TopicInfo::new(
        "/tracks",
        TrackedObjects::ROS_TYPE,
        TrackedObjects::definition(),
    );
    info.type_hash = Some(TrackedObjects::type_hash().to_string());
    let topic = writer.add_topic(&info).unwrap();
    let mut p = Perturbed::default();
    // id -> whether its latest appearance before frame 15 was lifted.
    let mut before: std::collections::BTreeMap<u64, bool> = Default::default();
    let mut renumbered = std::collections::BTreeSet::new();
    for (frame, raw) in reader.messages(&["/ground_truth"]).enumerate() {
        let raw = raw.unwrap();
        let mut msg: TrackedObjects = cdr::from_bytes(&raw.data).unwrap();
        for o in &mut msg.objects {
            if !o.classification.iter().any(|c| c.label == car) {
                continue;
            }
            let id = u64::from_be_bytes(o.object_id.uuid[8..].try_into().unwrap());
            let lifted = frame % 10 == 0 && id % 3 == 0;
            if lifted {
                o.kinematics.pose_with_covariance.pose.position.z += 10.0;
                p.moved += 1;
            }
            if frame < 15 {
                before.insert(id, lifted);
            } else if id % 4 == 1 {
                // A lifted first appearance hides the change from the devkit's switch rule.
                if renumbered.insert(id) && before.get(&id) == Some(&false) && !lifted {
                    p.switched += 1;
                }
                o.object_id.uuid[8..].copy_from_slice(&(id + 1_000_000).to_be_bytes());
            }
        }
        writer
            .write(topic, raw.log_time_ns, &cdr::to_bytes(&msg).unwrap())
            .unwrap();
    }
    writer.finish().unwrap();
    p
}

#[test]
fn bag_ground_truth_against_itself_and_a_perturbed_copy() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim");
    common::ppt(&[
        "sim",
        "--scenario",
        "urban",
        "--seconds",
        "6",
        "--seed",
        "5",
        "--agents",
        "30",
        "--out",
        bag.to_str().unwrap(),
    ]);
    let bag_s = bag.to_str().unwrap();
    let json = dir.path().join("self.json");
    let v = eval_json(
        &[
            "--gt",
            bag_s,
            "--tracks",
            bag_s,
            "--tracks-topic",
            "/ground_truth",
            // Every object of this sparse world; few are in view.
            "--whole-world",
        ],
        &json,
    );
    for class in ["car", "pedestrian"] {
        let n_gt = v[class]["clear"]["num_gt"].as_u64().unwrap();
        assert!(n_gt > 50, "{class}: only {n_gt} ground-truth boxes");
        let (samota, mota, motp, fp, fn_, ids) = metrics(&v, class);
        assert_eq!((fp, fn_, ids), (0, 0, 0), "{class}");
        assert!((samota - 1.0).abs() < 1e-12 && (mota - 1.0).abs() < 1e-12);
        assert!((motp - 1.0).abs() < 1e-9, "{class} MOTP {motp}");
    }

    let tracks = dir.path().join("perturbed");
    let p = perturbed_copy(&bag, &tracks);
    assert!(p.moved > 0 && p.switched > 0, "{p:?}");
    // The perturbation touches every car of the world, seen or not: score them all.
    let v = eval_json(
        &[
            "--gt",
            bag_s,
            "--tracks",
            tracks.to_str().unwrap(),
            "--whole-world",
        ],
        &dir.path().join("perturbed.json"),
    );
    let (_, mota, _, fp, fn_, ids) = metrics(&v, "car");
    assert_eq!((fp, fn_, ids), (p.moved, p.moved, p.switched));
    let n_gt = v["car"]["clear"]["num_gt"].as_u64().unwrap() as f64;
    let expect = 1.0 - (2 * p.moved + p.switched) as f64 / n_gt;
    assert!((mota - expect).abs() < 1e-12, "MOTA {mota} vs {expect}");
    // Pedestrians were not touched.
    let (samota, mota, ..) = metrics(&v, "pedestrian");
    assert!((samota - 1.0).abs() < 1e-12 && (mota - 1.0).abs() < 1e-12);
}

/// Copies `/ground_truth` of `src` into a new bag `dst` on `topic`, keeping only the objects
/// `keep(stamp, id)` says (all messages, possibly empty).
fn filtered_copy(src: &Path, dst: &Path, topic: &str, keep: impl Fn(u64, u64) -> bool) {
    let reader = BagReader::open(src).unwrap();
    let mut writer = BagWriter::create(dst, WriterOptions::default()).unwrap();
    let mut info = TopicInfo::new(
        topic,
        TrackedObjects::ROS_TYPE,
        TrackedObjects::definition(),
    );
    info.type_hash = Some(TrackedObjects::type_hash().to_string());
    let t = writer.add_topic(&info).unwrap();
    for raw in reader.messages(&["/ground_truth"]) {
        let raw = raw.unwrap();
        let mut msg: TrackedObjects = cdr::from_bytes(&raw.data).unwrap();
        msg.objects.retain(|o| {
            keep(
                raw.log_time_ns,
                ppt_pipeline::convert::id_of_uuid(&o.object_id),
            )
        });
        writer
            .write(t, raw.log_time_ns, &cdr::to_bytes(&msg).unwrap())
            .unwrap();
    }
    writer.finish().unwrap();
}

#[test]
fn visibility_round_trips_and_invisible_ground_truth_is_dont_care() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim");
    common::ppt(&[
        "sim",
        "--scenario",
        "intersection",
        "--seconds",
        "5",
        "--seed",
        "3",
        "--agents",
        "40",
        "--detectors",
        "lidar_good",
        "--out",
        bag.to_str().unwrap(),
    ]);
    // One visibility message per ground-truth message, same stamps, same objects in order.
    let reader = BagReader::open(&bag).unwrap();
    let gt: Vec<TrackedObjects> = reader
        .messages(&["/ground_truth"])
        .map(|m| cdr::from_bytes(&m.unwrap().data).unwrap())
        .collect();
    let vis: Vec<(u64, GroundTruthVisibility)> = reader
        .messages(&["/ground_truth/visibility"])
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, cdr::from_bytes(&m.data).unwrap())
        })
        .collect();
    assert_eq!(gt.len(), 50);
    assert_eq!(vis.len(), gt.len());
    let car = ppt_geometry::ObjectClass::Car.label();
    let mut visible = std::collections::BTreeSet::new();
    let (mut cars, mut visible_cars) = (0u64, 0u64);
    for (g, (_, v)) in gt.iter().zip(&vis) {
        assert_eq!(g.header.stamp, v.header.stamp);
        assert_eq!(v.header.frame_id, "base_link");
        assert_eq!(
            (v.max_range_m, v.fov_deg, v.max_occluded_fraction),
            (80.0, 360.0, 0.8)
        );
        assert_eq!(g.objects.len(), v.objects.len());
        for (o, ov) in g.objects.iter().zip(&v.objects) {
            assert_eq!(o.object_id, ov.object_id);
            let expect = ov.range_m <= 80.0 && ov.in_fov && ov.occluded_fraction < 0.8;
            assert_eq!(ov.visible, expect, "{ov:?}");
            let is_car = o.classification.iter().any(|c| c.label == car);
            cars += u64::from(is_car);
            if ov.visible {
                visible_cars += u64::from(is_car);
                let stamp = ppt_pipeline::convert::stamp_of(&v.header.stamp) as u64;
                visible.insert((stamp, ppt_pipeline::convert::id_of_uuid(&ov.object_id)));
            }
        }
    }
    assert!(
        visible_cars > 20 && visible_cars < cars,
        "{visible_cars} of {cars} car boxes visible"
    );

    // Against itself: only the visible cars count; with --whole-world every car does.
    let bag_s = bag.to_str().unwrap();
    let self_args = [
        "--gt",
        bag_s,
        "--tracks",
        bag_s,
        "--tracks-topic",
        "/ground_truth",
    ];
    let v = eval_json(&self_args, &dir.path().join("self.json"));
    assert_eq!(v["car"]["clear"]["num_gt"].as_u64(), Some(visible_cars));
    let (_, _, _, fp, fn_, ids) = metrics(&v, "car");
    assert_eq!((fp, fn_, ids), (0, 0, 0));
    let mut whole = self_args.to_vec();
    whole.push("--whole-world");
    let v = eval_json(&whole, &dir.path().join("whole.json"));
    assert_eq!(v["car"]["clear"]["num_gt"].as_u64(), Some(cars));

    // Tracks of only the invisible objects: no true positive, no false positive, every visible
    // car missed.
    let hidden = dir.path().join("hidden");
    filtered_copy(&bag, &hidden, "/tracks", |t, id| {
        !visible.contains(&(t, id))
    });
    let v = eval_json(
        &["--gt", bag_s, "--tracks", hidden.to_str().unwrap()],
        &dir.path().join("hidden.json"),
    );
    let c = &v["car"]["clear_all"];
    assert_eq!(c["tp"].as_u64(), Some(0), "{c}");
    assert_eq!(c["fp"].as_u64(), Some(0), "{c}");
    assert_eq!(c["fn_"].as_u64(), Some(visible_cars), "{c}");

    // A ground-truth bag without the visibility topic is scored whole-world, with a warning.
    let old = dir.path().join("old");
    filtered_copy(&bag, &old, "/ground_truth", |_, _| true);
    let out = common::ppt(&[
        "eval",
        "tracking",
        "--gt",
        old.to_str().unwrap(),
        "--tracks",
        bag_s,
        "--tracks-topic",
        "/ground_truth",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("warning: the ground-truth bag has no /ground_truth/visibility"),
        "{text}"
    );
}

/// `ppt eval tracking` on the files of `reference_eval/` (data folder README): by default (the
/// reference rules) the figures AB3DMOT's own `evaluate.py` printed on them, to 0.01 in every
/// column of `expected.json`; `--rules strict` keeps the figures of the earlier evaluator. (The
/// kitti crate's `real_data` test also checks every recall point.)
#[test]
fn eval_tracking_reproduces_ab3dmot_evaluate_py_on_kitti_files() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let dir = data.join("reference_eval");
    let Ok(text) = std::fs::read_to_string(dir.join("expected.json")) else {
        eprintln!("SKIP: {} not found", dir.join("expected.json").display());
        return;
    };
    let expected: serde_json::Value = serde_json::from_str(&text).unwrap();
    let out = tempfile::tempdir().unwrap();
    let labels = data.join("labels");
    let sets = [
        ("pc3t", data.join("tracks/pc3t/Car"), "car"),
        ("ours", dir.join("results/ours"), "car,pedestrian"),
    ];
    for (set, tracks, classes) in &sets {
        let args = |rules: Option<&'static str>| {
            let mut a = vec![
                "--gt".to_string(),
                labels.to_str().unwrap().to_string(),
                "--tracks".to_string(),
                tracks.to_str().unwrap().to_string(),
                "--classes".to_string(),
                classes.to_string(),
            ];
            if let Some(r) = rules {
                a.extend(["--rules".to_string(), r.to_string()]);
            }
            a
        };
        let json = out.path().join(format!("{set}.json"));
        let a = args(None);
        let v = eval_json(&a.iter().map(String::as_str).collect::<Vec<_>>(), &json);
        for class in classes.split(',') {
            let r = &v[class];
            let c = &r["clear"];
            assert_eq!(r["rules"], "reference");
            let n = |k: &str| c[k].as_f64().unwrap();
            let trajectories = n("mostly_tracked") + n("partially_tracked") + n("mostly_lost");
            let ours = [
                ("sAMOTA", 100.0 * r["samota"].as_f64().unwrap()),
                ("AMOTA", 100.0 * r["amota"].as_f64().unwrap()),
                ("AMOTP", 100.0 * r["amotp"].as_f64().unwrap()),
                (
                    "MOTA",
                    100.0 * (1.0 - (n("fn_") + n("fp") + n("id_switches")) / n("num_gt")),
                ),
                ("MOTP", 100.0 * n("similarity_sum") / n("tp")),
                ("TP", n("tp")),
                ("FP", n("fp")),
                ("FN", n("fn_")),
                ("IDS", n("id_switches")),
                ("FRAG", n("fragments")),
                ("MT", 100.0 * n("mostly_tracked") / trajectories),
                ("ML", 100.0 * n("mostly_lost") / trajectories),
            ];
            for (key, got) in ours {
                let want = expected[set][class][key].as_f64().unwrap();
                assert!(
                    (got - want).abs() <= 0.005 + 1e-9,
                    "{set} {class} {key}: {got:.4}, evaluate.py {want}"
                );
            }
        }
    }
    // Strict rules: pc3t car as the evaluator printed before (sAMOTA 90.30, MOTA 86.94).
    let (set, tracks, _) = &sets[0];
    let json = out.path().join(format!("{set}_strict.json"));
    let v = eval_json(
        &[
            "--gt",
            labels.to_str().unwrap(),
            "--tracks",
            tracks.to_str().unwrap(),
            "--classes",
            "car",
            "--rules",
            "strict",
        ],
        &json,
    );
    assert_eq!(v["car"]["rules"], "strict");
    let (samota, mota, _, fp, fn_, _) = metrics(&v, "car");
    assert_eq!(
        ((samota * 1e4).round(), (mota * 1e4).round(), fp, fn_),
        (9030.0, 8694.0, 806, 1243)
    );
}
