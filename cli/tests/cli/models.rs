//! The online trainer without DDS (`ppt models watch`, the rounds `ppt node trainer` runs) and
//! the model registry (issue #18): a round makes a version the forecaster then runs, a worse
//! candidate (trained on shuffled labels) is rejected and the live model stays, a kill in the
//! middle of training leaves the registry and the forecaster as they were, rollback.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use ppt_dataset::{read_dataset_tree, write_parquet};

use crate::common;

/// A 40 s simulated drive through `ppt run` with 8 s parts: five parts of one partition.
fn drive(dir: &Path) -> PathBuf {
    let bag = dir.join("drive");
    common::ppt(&[
        "sim",
        "--scenario",
        "urban",
        "--seconds",
        "40",
        "--seed",
        "3",
        "--out",
        bag.to_str().unwrap(),
    ]);
    common::run_cv(
        &bag,
        &dir.join("run"),
        &["--detector", "lidar_good", "--shard-seconds", "8"],
    )
}

fn watch(registry: &Path, dataset: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "models".to_string(),
        "watch".into(),
        "--rounds".into(),
        "1".into(),
    ];
    for p in [
        format!("dataset:={}", dataset.display()),
        format!("models:={}", registry.display()),
        "every_parts:=4".into(),
        "poll_s:=0.1".into(),
    ]
    .iter()
    .map(String::as_str)
    .chain(extra.iter().copied())
    {
        args.push("-p".into());
        args.push(p.to_string());
    }
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    String::from_utf8_lossy(&common::ppt(&refs).stdout).into_owned()
}

fn live(registry: &Path) -> String {
    std::fs::read_to_string(registry.join("current"))
        .unwrap()
        .trim()
        .to_string()
}

#[test]
fn trainer_rounds_make_versions_the_gate_rejects_worse_and_a_kill_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = drive(dir.path());
    let reg = dir.path().join("models");

    // A round with the gate off: the finetuned candidate becomes v0002, recorded.
    let decision = watch(&reg, &dataset, &["gate:=false", "epochs:=1"]);
    assert!(
        decision.contains("\"accepted\":true") && decision.contains("\"version\":2"),
        "{decision}"
    );
    assert_eq!(live(&reg), "v0002");
    let list =
        String::from_utf8_lossy(&common::ppt(&["models", "list", reg.to_str().unwrap()]).stdout)
            .into_owned();
    assert!(
        list.contains("* v0002 parent v0001") && list.contains("4 parts trained, 1 held out"),
        "{list}"
    );
    // The forecaster given the registry runs its live version.
    let run = dir.path().join("with_registry");
    let bag = dir.path().join("drive");
    common::ppt(&[
        "run",
        bag.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--model",
        reg.to_str().unwrap(),
    ]);
    // Its bag says so for every frame: /predictions/model, version 2, beside each /predictions.
    let reader = ppt_rosbag::BagReader::open(run.join("bag")).unwrap();
    let frames = reader.messages(&["/predictions"]).count();
    let versions: Vec<u32> = reader
        .messages(&["/predictions/model"])
        .map(|m| {
            ppt_msgs::cdr::from_bytes::<ppt_msgs::ppt_msgs::ModelVersion>(&m.unwrap().data)
                .unwrap()
                .version
        })
        .collect();
    assert!(frames > 0);
    assert_eq!(versions, vec![2; frames], "the version of every frame");

    // Shuffled labels: new parts whose tracks' positions are permuted in time (no motion a
    // model could learn), the newest one real, so the gate scores on the truth.
    let (real, _) = read_dataset_tree(&dataset).unwrap();
    let shuffled_root = dir.path().join("shuffled");
    let part_dir = shuffled_root.join("source=s/log=shuffled");
    std::fs::create_dir_all(&part_dir).unwrap();
    let mut bad = real.clone();
    bad.merge_split_tracks();
    for (i, t) in bad.tracks.iter_mut().enumerate() {
        let n = t.states.len();
        let pos: Vec<(f64, f64)> = t.states.iter().map(|s| (s.x, s.y)).collect();
        for (k, s) in t.states.iter_mut().enumerate() {
            let (x, y) = pos[(k * 7 + i) % n];
            (s.x, s.y) = (x + 3.0 * ((k % 5) as f64), y - 2.0 * ((k % 3) as f64));
        }
    }
    for n in 0..4 {
        write_parquet(&part_dir.join(format!("part-{n:05}.parquet")), &bad).unwrap();
    }
    std::thread::sleep(Duration::from_millis(20));
    let mut truth = real.clone();
    truth.merge_split_tracks();
    for t in &mut truth.tracks {
        t.log = "shuffled".into();
    }
    write_parquet(&part_dir.join("part-00004.parquet"), &truth).unwrap();
    let decision = watch(&reg, &shuffled_root, &["epochs:=3", "lr:=0.01"]);
    assert!(decision.contains("\"accepted\":false"), "{decision}");
    let v: serde_json::Value = serde_json::from_str(decision.trim()).unwrap();
    assert!(
        v["candidate_min_ade"].as_f64().unwrap() > v["live_min_ade"].as_f64().unwrap(),
        "{decision}"
    );
    assert_eq!(live(&reg), "v0002", "the live model stays");

    // SIGKILL of the trainer and its training process mid-round: nothing changes, and the
    // registry still forecasts.
    let more = dir.path().join("more/source=s/log=more");
    std::fs::create_dir_all(&more).unwrap();
    for n in 0..5 {
        let mut t = truth.clone();
        for track in &mut t.tracks {
            track.log = "more".into();
        }
        write_parquet(&more.join(format!("part-{n:05}.parquet")), &t).unwrap();
    }
    let before: Vec<(String, Vec<u8>)> = common::files_under(&reg)
        .into_iter()
        .filter(|(n, _)| !n.starts_with('.'))
        .collect();
    let mut child = {
        use std::os::unix::process::CommandExt;
        Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(["models", "watch", "--rounds", "1"])
            .args([
                "-p",
                &format!("dataset:={}", dir.path().join("more").display()),
            ])
            .args(["-p", &format!("models:={}", reg.display())])
            .args([
                "-p",
                "every_parts:=4",
                "-p",
                "poll_s:=0.1",
                "-p",
                "epochs:=200",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .unwrap()
    };
    let start = Instant::now();
    let candidate_seen = loop {
        let seen = std::fs::read_dir(&reg)
            .unwrap()
            .flatten()
            .any(|e| e.file_name().to_string_lossy().starts_with(".candidate-"));
        if seen || start.elapsed() > Duration::from_secs(30) {
            break seen;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill(2) on the process group of our own child.
    assert_eq!(
        unsafe { libc::kill(-(child.id() as i32), libc::SIGKILL) },
        0
    );
    child.wait().unwrap();
    assert!(candidate_seen, "training had started");
    let after: Vec<(String, Vec<u8>)> = common::files_under(&reg)
        .into_iter()
        .filter(|(n, _)| !n.starts_with('.'))
        .collect();
    assert!(after == before, "the kill changed the registry");
    assert_eq!(live(&reg), "v0002");
    let run2 = dir.path().join("after_kill");
    common::ppt(&[
        "run",
        bag.to_str().unwrap(),
        "--out",
        run2.to_str().unwrap(),
        "--model",
        reg.to_str().unwrap(),
    ]);

    // Rollback.
    common::ppt(&["models", "rollback", reg.to_str().unwrap(), "1"]);
    assert_eq!(live(&reg), "v0001");
}
