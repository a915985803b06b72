//! `ppt track --kitti` then `ppt eval tracking` on KITTI train sequences 0000 and 0005 with
//! PointRCNN detections: the Car metrics stay above floors a little below what was measured
//! (sAMOTA 81.3, MOTA 76.4, MOTP 79.4 with configs/tracker/ab3dmot.toml).

mod common;

#[test]
fn ab3dmot_on_kitti_train_sequences_keeps_its_quality() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let tracks = out.path().join("tracks");
    let json = out.path().join("eval.json");
    let data = data.to_str().unwrap();
    common::ppt(&[
        "track",
        "--kitti",
        data,
        "--seqs",
        "0,5",
        "--kitti-out",
        tracks.to_str().unwrap(),
    ]);
    assert!(tracks.join("0000.txt").exists() && tracks.join("0005.txt").exists());
    let table = common::ppt(&[
        "eval",
        "tracking",
        "--data",
        data,
        "--tracks",
        tracks.to_str().unwrap(),
        "--seqs",
        "0,5",
        "--classes",
        "car",
        "--json",
        json.to_str().unwrap(),
    ]);
    let table = String::from_utf8_lossy(&table.stdout);
    assert!(table.contains("sAMOTA") && table.contains("car"), "{table}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let car = &v["car"];
    let samota = car["samota"].as_f64().unwrap();
    let c = &car["clear"];
    let n_gt = c["num_gt"].as_f64().unwrap();
    let mota = 1.0
        - (c["fn_"].as_f64().unwrap()
            + c["fp"].as_f64().unwrap()
            + c["id_switches"].as_f64().unwrap())
            / n_gt;
    let motp = c["similarity_sum"].as_f64().unwrap() / c["tp"].as_f64().unwrap();
    eprintln!("car sAMOTA {samota:.4} MOTA {mota:.4} MOTP {motp:.4}");
    assert!(n_gt > 1000.0, "ground truth not loaded: {n_gt}");
    assert!(samota >= 0.78, "sAMOTA {samota}");
    assert!(mota >= 0.73, "MOTA {mota}");
    assert!(motp >= 0.76, "MOTP {motp}");
}
