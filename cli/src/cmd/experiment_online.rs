//! `ppt experiment` for an online study (`kind = "online"`, issue #18): what the online loop
//! buys, measured through the live nodes. A starting model is trained on pseudo-labels of
//! another scenario; then, for each seed, one long simulated drive is played in real time
//! through `ppt launch` twice: with `--models` (the trainer finetunes the forecaster on the
//! recorder's parts and the forecaster swaps in every version the gate accepts) and with the
//! starting model fixed. Each arm's recorded `/predictions` are scored against the drive's
//! ground truth window by window, and `/predictions/model` says which version made each frame.
//! DDS stays in a loopback-only namespace: outside one the command re-executes itself under
//! `scripts/netns`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use ppt_experiments::online::{write_online_report, OnlineStudyConfig, SeedRun, WindowScore};
use ppt_forecast::E2eReport;
use ppt_msgs::ppt_msgs::ModelVersion;
use ppt_pipeline::names::{MODEL_VERSION_TOPIC, PREDICTIONS_TOPIC, TRACKS_TOPIC};
use ppt_rosbag::BagReader;

use super::e2e_forecast::{evaluate_forecast_bags_by_window, E2eBagOptions};

pub use ppt_experiments::online::is_online;

/// Runs the online study of `text` (from `config`) into `out`.
pub fn run(config: &Path, text: &str, out: &Path, quick: bool) -> Result<()> {
    let mut cfg = OnlineStudyConfig::from_toml(text, &config.display().to_string())?;
    if quick {
        cfg = cfg.quick()?;
    }
    let start = Instant::now();
    let work = out.join("work");
    if work.exists() {
        bail!(
            "{} holds the work of an earlier run; choose a fresh --out (or remove it)",
            work.display()
        );
    }
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let ppt = std::env::current_exe().context("locating the ppt binary")?;
    let runner = Runner { ppt, work };
    let model = runner.start_model(&cfg)?;
    let mut runs = Vec::new();
    for &seed in &cfg.seeds {
        runs.push(runner.seed(&cfg, seed, &model)?);
    }
    let d = &cfg.drive;
    let s = &cfg.start;
    let intro = vec![
        format!(
            "Seeds {:?}. Each seed's drive: `ppt sim --scenario {} --seconds {} --seed 1000×seed`, \
             detector `{}`, played at rate {} through `ppt launch` (the four nodes over DDS, \
             `forecaster.every_frame:=true`, the recorder committing a part every {} s): once \
             with `--models` (the trainer closing the loop, parameters {:?}), once with the \
             starting model fixed (`--model`).",
            cfg.seeds,
            d.scenario,
            d.seconds,
            d.detector,
            d.rate,
            d.shard_seconds,
            cfg.trainer_params(),
        ),
        format!(
            "Starting model (both arms, every seed): `ppt train --epochs {} --stride {}` on the \
             pseudo-labels (`ppt run --model cv`) of {} {} s `{}` drives (seeds 101…), a \
             scenario the study drive is not.",
            s.epochs, s.stride, s.drives, s.seconds, s.scenario
        ),
        format!(
            "Scores: end-to-end minADE6 / minFDE6 of the recorded /predictions against the \
             drive's /ground_truth (as `ppt eval forecast --gt BAG --predictions BAG`), per \
             {} s window of forecast stamps; the version of each frame from /predictions/model.",
            cfg.window_s
        ),
    ];
    let written = write_online_report(
        out,
        &cfg,
        quick,
        &runs,
        &intro,
        start.elapsed().as_secs_f64(),
    )?;
    for p in written {
        println!("{}", p.display());
    }
    Ok(())
}

/// Runs `ppt` subcommands into a work folder, each with its own log.
struct Runner {
    ppt: PathBuf,
    work: PathBuf,
}

impl Runner {
    /// Runs `ppt ARGS`, its output into `work/LOG.log`; fails with the log's tail.
    fn ppt(&self, log: &str, args: &[String]) -> Result<()> {
        let path = self.work.join(format!("{log}.log"));
        let file =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let err = file.try_clone().context("duplicating a log file")?;
        tracing::info!("online study: ppt {}", args.join(" "));
        let status = Command::new(&self.ppt)
            .args(args)
            .stdout(file)
            .stderr(err)
            .status()
            .with_context(|| format!("running {} {}", self.ppt.display(), args.join(" ")))?;
        if !status.success() {
            let text = std::fs::read_to_string(&path).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(8).collect();
            bail!(
                "`ppt {}` failed ({status}); log {}:\n{}",
                args.join(" "),
                path.display(),
                tail.into_iter().rev().collect::<Vec<_>>().join("\n")
            );
        }
        Ok(())
    }

    fn path(&self, name: &str) -> String {
        self.work.join(name).display().to_string()
    }

    /// Simulates a drive into `work/NAME`.
    fn sim(
        &self,
        name: &str,
        scenario: &str,
        seconds: f64,
        seed: u64,
        detector: &str,
    ) -> Result<String> {
        let out = self.path(name);
        let args: Vec<String> = [
            "sim",
            "--scenario",
            scenario,
            "--seconds",
            &seconds.to_string(),
            "--seed",
            &seed.to_string(),
            "--detectors",
            detector,
            "--default-detector",
            detector,
            "--out",
            &out,
        ]
        .map(String::from)
        .to_vec();
        self.ppt(&format!("sim_{name}"), &args)?;
        Ok(out)
    }

    /// The starting model: pseudo-labels of the start scenario's drives, trained on.
    fn start_model(&self, cfg: &OnlineStudyConfig) -> Result<String> {
        let s = &cfg.start;
        let detector = &cfg.drive.detector;
        let mut data = Vec::new();
        for i in 0..s.drives {
            let seed = 101 + i as u64;
            let bag = self.sim(
                &format!("start{seed}"),
                &s.scenario,
                s.seconds,
                seed,
                detector,
            )?;
            let run = self.path(&format!("start{seed}_run"));
            self.ppt(
                &format!("run_start{seed}"),
                &[
                    "run".into(),
                    bag,
                    "--out".into(),
                    run.clone(),
                    "--detector".into(),
                    detector.clone(),
                    "--model".into(),
                    "cv".into(),
                ],
            )?;
            data.push(format!("{run}/dataset"));
        }
        let model = self.path("start_model");
        let mut args = vec!["train".to_string(), "--data".into()];
        args.extend(data);
        args.extend(
            [
                "--epochs",
                &s.epochs.to_string(),
                "--stride",
                &s.stride.to_string(),
                "--seed",
                "0",
                "--out",
                &model,
            ]
            .map(String::from),
        );
        self.ppt("train_start", &args)?;
        Ok(model)
    }

    /// One seed: the drive, both arms through the live nodes, their scores.
    fn seed(&self, cfg: &OnlineStudyConfig, seed: u64, model: &str) -> Result<SeedRun> {
        let d = &cfg.drive;
        let drive = self.sim(
            &format!("s{seed}_drive"),
            &d.scenario,
            d.seconds,
            1000 * seed,
            &d.detector,
        )?;
        let arm = |name: &str, with_loop: bool| -> Result<PathBuf> {
            let dir = self.work.join(format!("s{seed}_{name}"));
            let live = dir.join("live");
            let mut args: Vec<String> = vec![
                "launch".into(),
                "--bag".into(),
                drive.clone(),
                "--rate".into(),
                d.rate.to_string(),
                "--model".into(),
                model.into(),
                "--dataset".into(),
                dir.join("dataset").display().to_string(),
                "--record".into(),
                live.display().to_string(),
            ];
            let mut params = vec![
                format!("recorder.shard_seconds:={}", d.shard_seconds),
                format!("recorder.detector:={}", d.detector),
                format!("tracker.detector_profile:={}", d.detector),
                "forecaster.every_frame:=true".into(),
            ];
            if with_loop {
                args.extend(["--models".into(), dir.join("models").display().to_string()]);
                params.extend(
                    cfg.trainer_params()
                        .into_iter()
                        .map(|p| format!("trainer.{p}")),
                );
            }
            for p in params {
                args.extend(["--param".into(), p]);
            }
            self.ppt(&format!("launch_s{seed}_{name}"), &args)?;
            Ok(dir)
        };
        let looped = arm("loop", true)?;
        let fixed = arm("fixed", false)?;
        let window_ns = (cfg.window_s * 1e9).round() as i64;
        let opts = E2eBagOptions::default();
        let drive = Path::new(&drive);
        let (loop_all, loop_windows) =
            evaluate_forecast_bags_by_window(drive, &looped.join("live"), &opts, window_ns)?;
        let (fixed_all, fixed_windows) =
            evaluate_forecast_bags_by_window(drive, &fixed.join("live"), &opts, window_ns)?;
        let t0 = loop_windows.first().map_or(0, |(s, _)| *s);
        let scores = |w: &[(i64, E2eReport)]| -> Vec<WindowScore> {
            w.iter()
                .map(|(s, r)| window_score((*s - t0) as f64 * 1e-9, r))
                .collect()
        };
        let (versions, frames_by_version) = versions(&looped.join("live"), t0)?;
        let (accepted, rejected, failed) = decisions(&looped.join("models"))?;
        let count = |dir: &Path, topic: &str| -> Result<u64> {
            let reader = BagReader::open(dir.join("live"))
                .with_context(|| format!("opening {}", dir.join("live").display()))?;
            Ok(reader.messages(&[topic]).count() as u64)
        };
        Ok(SeedRun {
            seed,
            with_loop: scores(&loop_windows),
            without: scores(&fixed_windows),
            whole_loop: (
                loop_all.report.overall.min_ade,
                loop_all.report.overall.min_fde,
            ),
            whole_without: (
                fixed_all.report.overall.min_ade,
                fixed_all.report.overall.min_fde,
            ),
            versions,
            frames_by_version,
            accepted,
            rejected,
            failed,
            frames: [
                count(&looped, PREDICTIONS_TOPIC)?,
                count(&fixed, PREDICTIONS_TOPIC)?,
                count(&looped, TRACKS_TOPIC)?,
                count(&fixed, TRACKS_TOPIC)?,
            ],
        })
    }
}

/// A window's report as the study's numbers (NaN where nothing was scored).
fn window_score(start_s: f64, r: &E2eReport) -> WindowScore {
    let o = &r.overall;
    WindowScore {
        start_s,
        min_ade: if o.ade_count > 0 { o.min_ade } else { f64::NAN },
        min_fde: if o.fde_count > 0 { o.min_fde } else { f64::NAN },
        ade_count: o.ade_count,
        fde_count: o.fde_count,
    }
}

/// Frames forecast by each registry version.
type VersionFrames = BTreeMap<u32, u64>;

/// From a recording's `/predictions/model`: when each version forecast its first frame
/// (seconds after `t0`), and the frames of each.
fn versions(live: &Path, t0: i64) -> Result<(Vec<(f64, u32)>, VersionFrames)> {
    let reader = BagReader::open(live).with_context(|| format!("opening {}", live.display()))?;
    let mut frames: Vec<(i64, u32)> = Vec::new();
    for m in reader.messages(&[MODEL_VERSION_TOPIC]) {
        let m =
            m.with_context(|| format!("reading {MODEL_VERSION_TOPIC} of {}", live.display()))?;
        let v: ModelVersion = ppt_msgs::cdr::from_bytes(&m.data)
            .with_context(|| format!("decoding {MODEL_VERSION_TOPIC}"))?;
        let stamp = ppt_pipeline::convert::stamp_of(&v.header.stamp);
        frames.push((stamp, v.version));
    }
    frames.sort();
    let mut first: Vec<(f64, u32)> = Vec::new();
    let mut counts = BTreeMap::new();
    for (stamp, v) in frames {
        *counts.entry(v).or_insert(0u64) += 1;
        if first.last().is_none_or(|(_, last)| *last != v) {
            first.push(((stamp - t0) as f64 * 1e-9, v));
        }
    }
    Ok((first, counts))
}

/// Trainer rounds of a registry's `decisions.jsonl`: (accepted, rejected, failed).
fn decisions(models: &Path) -> Result<(usize, usize, usize)> {
    let path = models.join(ppt_forecast::registry::DECISIONS_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((0, 0, 0)),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let mut n = (0, 0, 0);
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let v: serde_json::Value =
            serde_json::from_str(line).with_context(|| format!("a line of {}", path.display()))?;
        if v.get("error").is_some() {
            n.2 += 1;
        } else if v.get("accepted").and_then(|a| a.as_bool()) == Some(true) {
            n.0 += 1;
        } else {
            n.1 += 1;
        }
    }
    Ok(n)
}
