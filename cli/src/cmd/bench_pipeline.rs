//! `ppt bench pipeline`: the four nodes (detections, tracker, forecaster, recorder) as separate
//! `ppt node` processes over DDS on loopback, fed by `ppt play` from a simulated bag at 10 Hz,
//! once per object count. A fifth process, `ppt node probe`, writes the receive time of every
//! `/detections`, `/detections/valid/primary`, `/tracks` and `/predictions` message by header
//! stamp; all processes share the machine's clock, so
//!
//! - end-to-end latency = probe receipt of `/predictions` - probe receipt of `/detections`,
//! - tracker latency = probe receipt of `/tracks` - probe receipt of `/detections/valid/primary`
//!   (one DDS hop plus the tracker's work),
//!
//! per stamp. Per-node CPU comes from `/proc/PID/stat` (utime + stime) sampled over the
//! playback window; dropped messages compare what each publisher's final diagnostics line
//! says it published with what each subscriber's says it received.
//!
//! DDS discovery is multicast, so the benchmark only ever runs inside a loopback-only network
//! namespace: when started outside one it re-executes itself under `scripts/netns`, and it
//! refuses to start any node if it still sees another interface.

use std::collections::BTreeMap;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_nodes::launch::{stop_in_order, stop_order, tail, LaunchSpec, Process};

/// Set in the environment of the re-executed benchmark, so it never re-executes twice.
const NETNS_MARK: &str = "PPT_BENCH_PIPELINE_IN_NETNS";
/// Detector profile of the bench bags: the `lidar_good` profile with unlimited range and no
/// occlusion losses, so nearly every simulated agent is detected in every frame.
const BASE_PROFILE: &str = include_str!("../../../profiles/detectors/lidar_good.toml");
/// Name of that profile (and of the `/detections/<name>` topic of the bags).
const PROFILE_NAME: &str = "bench";
/// DDS domain of the benchmark's processes (the namespace is private anyway).
const DOMAIN: &str = "42";
/// Topics the probe times.
pub(crate) const T_DET: &str = "/detections";
const T_VALID: &str = "/detections/valid/primary";
const T_TRACKS: &str = "/tracks";
pub(crate) const T_PRED: &str = "/predictions";

/// Arguments of `ppt bench pipeline`.
#[derive(Args)]
pub struct BenchPipelineArgs {
    /// Simulated agents (objects) of each run.
    #[arg(long, value_delimiter = ',', default_value = "20,100,300")]
    agents: Vec<usize>,
    /// Seconds of each simulated drive (played at 10 Hz, in real time).
    #[arg(long, default_value_t = 20.0)]
    seconds: f64,
    /// Scenario of the simulated drives.
    #[arg(long, default_value = "urban")]
    scenario: String,
    /// Forecaster: `default` (the shipped model), `cv` or a model folder [default: default].
    #[arg(long, value_name = "default|cv|DIR")]
    model: Option<String>,
    /// Extra forecaster node parameter `name:=value` (repeatable), e.g. `threads:=1`.
    #[arg(long = "forecaster-param", value_name = "NAME:=VALUE")]
    forecaster_params: Vec<String>,
    /// Keep-last depth of every reliable topic.
    #[arg(long, default_value_t = 100)]
    qos_depth: usize,
    /// Runs of each object count, interleaved (all counts once, then again): the host's noise
    /// moves a single run's p99 by a fifth, so a target is judged over several.
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Working folder for bags, logs and probe files (default: a fresh temporary folder,
    /// removed afterwards).
    #[arg(long)]
    work: Option<PathBuf>,
    /// The `scripts/netns` launcher to re-execute under (default: the workspace's).
    #[arg(long)]
    netns: Option<PathBuf>,
    /// Also run each count with `ppt node trainer` beside the pipeline (finetuning the shipped
    /// model on the recorder's 4 s parts as they come, gate open, niced, one thread; the
    /// forecaster follows its registry), right after the run without, and print both.
    #[arg(long)]
    with_trainer: bool,
    /// Extra trainer node parameter `name:=value` (repeatable) for `--with-trainer`, e.g.
    /// `gate:=true` (the bench opens the gate by default, so that versions are swapped in).
    #[arg(long = "trainer-param", value_name = "NAME:=VALUE")]
    trainer_params: Vec<String>,
}

/// What one run measured.
struct RunResult {
    agents: usize,
    /// The trainer ran beside the pipeline.
    trainer: bool,
    /// Model versions the forecaster ran (with the trainer).
    versions: usize,
    frames: usize,
    detections_per_frame: f64,
    tracks_per_frame: f64,
    e2e_ms: Option<[f64; 3]>,
    frames_without_predictions: usize,
    tracker_p99_ms: Option<f64>,
    /// The tracker node's own step time, p99 (from its diagnostics line).
    tracker_step_p99_ms: Option<f64>,
    /// The forecaster node's own forecast time, p99.
    forecast_p99_ms: Option<f64>,
    /// Per node: percent of one core over the playback window.
    cpu: Vec<(String, f64)>,
    /// Per link `publisher topic -> subscriber`: messages lost.
    drops: Vec<(String, u64)>,
    /// 1-minute load average right after the run (other work on the machine skews timings).
    load_1min: f64,
}

impl BenchPipelineArgs {
    /// Runs every object count and prints the table.
    pub fn run(self) -> Result<()> {
        if !only_loopback()? {
            return reexec_in_netns(self.netns.as_deref());
        }
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds >= 2.0,
            "--seconds must be at least 2"
        );
        anyhow::ensure!(self.repeat >= 1, "--repeat must be at least 1");
        let (work, profile) = prepare_work(self.work.as_deref(), "pipeline")?;
        let ppt = std::env::current_exe().context("finding the ppt binary")?;
        let mut results = Vec::new();
        let variants: &[bool] = if self.with_trainer {
            &[false, true]
        } else {
            &[false]
        };
        let runs = (0..self.repeat).flat_map(|r| {
            self.agents
                .iter()
                .flat_map(move |n| variants.iter().map(move |t| (r, *n, *t)))
        });
        for (round, n, trainer) in runs {
            let tag = if trainer { "_trainer" } else { "" };
            let dir = if self.repeat == 1 {
                work.join(format!("agents_{n}{tag}"))
            } else {
                work.join(format!("agents_{n}{tag}_run{}", round + 1))
            };
            if dir.exists() {
                std::fs::remove_dir_all(&dir)
                    .with_context(|| format!("clearing {}", dir.display()))?;
            }
            std::fs::create_dir_all(&dir)?;
            eprintln!(
                "bench pipeline: {n} agents{}, run {} of {} ({})",
                if trainer { " with the trainer" } else { "" },
                round + 1,
                self.repeat,
                dir.display()
            );
            results.push(
                self.run_one(&ppt, &profile, &dir, n, trainer)
                    .with_context(|| format!("run with {n} agents (logs in {})", dir.display()))?,
            );
        }
        self.print(&results);
        if self.work.is_none() {
            std::fs::remove_dir_all(&work).ok();
        }
        Ok(())
    }

    fn harness<'a>(&'a self, ppt: &'a Path, profile: &'a Path, trainer: bool) -> Harness<'a> {
        Harness {
            ppt,
            profile,
            scenario: &self.scenario,
            qos_depth: self.qos_depth,
            model: self.model.as_deref(),
            forecaster_params: &self.forecaster_params,
            trainer: trainer.then_some(self.trainer_params.as_slice()),
        }
    }

    fn run_one(
        &self,
        ppt: &Path,
        profile: &Path,
        dir: &Path,
        agents: usize,
        trainer: bool,
    ) -> Result<RunResult> {
        let harness = self.harness(ppt, profile, trainer);
        let bag = harness.simulate(dir, agents, self.seconds)?;
        let mut running = harness.start(dir, &bag, &[])?;
        // Sample the nodes' CPU time until playback ends.
        let limit = Instant::now() + Duration::from_secs_f64(self.seconds + 60.0);
        let mut samples: Vec<(i64, Vec<u64>)> = Vec::new();
        let play_status = loop {
            samples.push((wall_ns(), running.cpu_ticks()));
            if let Some(s) = running.play.child.try_wait()? {
                break Some(s);
            }
            if Instant::now() > limit {
                break None;
            }
            std::thread::sleep(Duration::from_millis(100));
        };
        let Finished {
            procs,
            probe,
            play_diag,
            node_diag,
        } = running.finish(play_status)?;
        let det = probe.get(T_DET).cloned().unwrap_or_default();
        let frames = det.len();
        anyhow::ensure!(
            frames > 0,
            "the probe saw no /detections:\n{}",
            procs
                .first()
                .and_then(|p| p.log.as_deref())
                .map(tail)
                .unwrap_or_default()
        );
        let latencies = |from: &str, to: &str| -> Vec<f64> {
            let (Some(a), Some(b)) = (probe.get(from), probe.get(to)) else {
                return Vec::new();
            };
            let mut v: Vec<f64> = a
                .iter()
                .filter_map(|(s, (t0, _))| b.get(s).map(|(t1, _)| (t1 - t0) as f64 * 1e-6))
                .collect();
            v.sort_by(f64::total_cmp);
            v
        };
        let e2e = latencies(T_DET, T_PRED);
        let tracker = latencies(T_VALID, T_TRACKS);
        // The playback window as the probe saw it, for the CPU figures.
        let (t_first, t_last) = (
            det.values().map(|(t, _)| *t).min().unwrap_or(0),
            probe
                .values()
                .flat_map(|m| m.values().map(|(t, _)| *t))
                .max()
                .unwrap_or(0),
        );
        let cpu = cpu_over(&samples, t_first, t_last)
            .into_iter()
            .zip(&procs)
            .map(|(c, p)| (p.name.clone(), c))
            .collect();

        let get = |name: &str| node_diag.get(name).cloned().unwrap_or_default();
        let (t, f) = (get("tracker"), get("forecaster"));
        let drops = links(&play_diag, &node_diag)
            .into_iter()
            .map(|l| (l.name, l.sent.saturating_sub(l.received)))
            .collect();
        // Versions the forecaster ran: `frames_vNNNN=` of its last diagnostics line.
        let versions = procs
            .iter()
            .find(|p| p.name == "forecaster")
            .and_then(|p| p.log.as_deref())
            .and_then(|l| std::fs::read_to_string(l).ok())
            .and_then(|text| {
                let last = text.lines().rev().find(|l| l.contains("diagnostics: "))?;
                Some(
                    last.split_whitespace()
                        .filter(|w| w.starts_with("frames_v"))
                        .count(),
                )
            })
            .unwrap_or(0);
        Ok(RunResult {
            agents,
            trainer,
            versions,
            frames,
            detections_per_frame: mean_objects(&probe, T_DET),
            tracks_per_frame: mean_objects(&probe, T_TRACKS),
            frames_without_predictions: frames.saturating_sub(e2e.len()),
            e2e_ms: (!e2e.is_empty()).then(|| {
                [
                    quantile(&e2e, 0.5),
                    quantile(&e2e, 0.99),
                    quantile(&e2e, 1.0),
                ]
            }),
            tracker_p99_ms: (!tracker.is_empty()).then(|| quantile(&tracker, 0.99)),
            tracker_step_p99_ms: t.times_us.get("step_p99_us").map(|us| *us as f64 * 1e-3),
            forecast_p99_ms: f
                .times_us
                .get("forecast_p99_us")
                .map(|us| *us as f64 * 1e-3),
            cpu,
            drops,
            load_1min: std::fs::read_to_string("/proc/loadavg")
                .ok()
                .and_then(|l| l.split_whitespace().next()?.parse().ok())
                .unwrap_or(f64::NAN),
        })
    }

    fn print(&self, results: &[RunResult]) {
        println!(
            "pipeline benchmark: detections -> tracker -> forecaster -> recorder as `ppt node` \
             processes over DDS (loopback, private namespace), fed by `ppt play` at 10 Hz for {} s \
             ({} scenario), forecaster {}, qos depth {}",
            self.seconds,
            self.scenario,
            self.model.as_deref().unwrap_or(ppt_forecast::SHIPPED),
            self.qos_depth
        );
        let cols = [
            "agents", "trainer", "det/fr", "trk/fr", "frames", "e2e med", "e2e p99", "e2e max",
            "trk p99", "step p99", "fc p99", "dropped", "det%", "trk%", "fc%", "rec%", "trn%",
            "load",
        ];
        let widths = [7, 9, 8, 8, 8, 9, 9, 9, 9, 10, 8, 9, 7, 7, 7, 7, 7, 7];
        let row = |cells: Vec<String>| {
            cells
                .iter()
                .zip(widths)
                .map(|(c, w)| format!("{c:>w$}"))
                .collect::<String>()
        };
        println!("{}", row(cols.iter().map(|c| c.to_string()).collect()));
        for r in results {
            let ms = |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "-".into());
            let cpu = |n: &str| {
                r.cpu
                    .iter()
                    .find(|(name, _)| *name == n)
                    .map(|(_, c)| format!("{c:.1}"))
                    .unwrap_or_else(|| "-".into())
            };
            let dropped: u64 = r.drops.iter().map(|(_, d)| d).sum();
            println!(
                "{}",
                row(vec![
                    r.agents.to_string(),
                    if r.trainer {
                        format!("{} v", r.versions)
                    } else {
                        "-".into()
                    },
                    format!("{:.1}", r.detections_per_frame),
                    format!("{:.1}", r.tracks_per_frame),
                    r.frames.to_string(),
                    ms(r.e2e_ms.map(|e| e[0])),
                    ms(r.e2e_ms.map(|e| e[1])),
                    ms(r.e2e_ms.map(|e| e[2])),
                    ms(r.tracker_p99_ms),
                    ms(r.tracker_step_p99_ms),
                    ms(r.forecast_p99_ms),
                    dropped.to_string(),
                    cpu("detections"),
                    cpu("tracker"),
                    cpu("forecaster"),
                    cpu("recorder"),
                    cpu("trainer"),
                    format!("{:.1}", r.load_1min),
                ])
            );
        }
        println!(
            "ms; e2e: probe receipt of /detections to /predictions of the same stamp; trk: \
             /detections/valid/primary to /tracks (one DDS hop + the tracker); step / fc: the \
             tracker's step and the forecaster's call inside their nodes (10 us resolution); \
             CPU: % of one core over the playback window (trn: the trainer node and its \
             training processes' share is not in it, see docs/online.md); trainer: model \
             versions the forecaster ran; load: 1-min load average after the run ({} cores)",
            std::thread::available_parallelism().map_or(0, |n| n.get())
        );
        let median_p99 = |n: usize, trainer: bool| -> Option<(usize, f64, f64, f64)> {
            let mut p99: Vec<f64> = results
                .iter()
                .filter(|r| r.agents == n && r.trainer == trainer)
                .filter_map(|r| r.e2e_ms.map(|e| e[1]))
                .collect();
            p99.sort_by(f64::total_cmp);
            Some((p99.len(), *p99.first()?, quantile(&p99, 0.5), *p99.last()?))
        };
        for &n in &self.agents {
            for trainer in [false, true] {
                if let Some((k, lo, med, hi)) = median_p99(n, trainer).filter(|_| self.repeat > 1) {
                    println!(
                        "  {n} agents{}: e2e p99 over {k} runs: min {lo:.2}, median {med:.2}, max {hi:.2} ms",
                        if trainer { " with the trainer" } else { "" }
                    );
                }
            }
            if let (Some(a), Some(b)) = (median_p99(n, false), median_p99(n, true)) {
                println!(
                    "  {n} agents: e2e p99 with the trainer / without: {:.2} (median over runs)",
                    b.2 / a.2
                );
            }
        }
        for r in results {
            let lost: Vec<String> = r
                .drops
                .iter()
                .filter(|(_, d)| *d > 0)
                .map(|(l, d)| format!("{l}: {d}"))
                .collect();
            if !lost.is_empty() || r.frames_without_predictions > 0 {
                println!(
                    "  {} agents: {} frame(s) without predictions; lost {}",
                    r.agents,
                    r.frames_without_predictions,
                    if lost.is_empty() {
                        "none".into()
                    } else {
                        lost.join(", ")
                    }
                );
            }
        }
    }
}

/// What both pipeline benchmarks (`bench pipeline`, `bench soak`) run: a simulated drive, the
/// probe and the four nodes as `ppt node` processes, and `ppt play` feeding them.
pub(crate) struct Harness<'a> {
    /// The `ppt` binary.
    pub ppt: &'a Path,
    /// The bench detector profile ([`prepare_work`]).
    pub profile: &'a Path,
    /// Scenario of the simulated drive.
    pub scenario: &'a str,
    /// Keep-last depth of every reliable topic.
    pub qos_depth: usize,
    /// The forecaster's `model` parameter, if given.
    pub model: Option<&'a str>,
    /// Further forecaster parameters `name:=value`.
    pub forecaster_params: &'a [String],
    /// Run `ppt node trainer` beside the pipeline with these further parameters, the
    /// forecaster following its registry.
    pub trainer: Option<&'a [String]>,
}

/// The processes of a started run.
pub(crate) struct Running {
    /// The probe, then the pipeline's nodes as the launch description starts them.
    pub procs: Vec<Process>,
    /// `ppt play`.
    pub play: Process,
    csv: PathBuf,
    play_log: PathBuf,
}

/// A run after every process stopped: what the probe saw and what each process counted.
pub(crate) struct Finished {
    /// The processes in start order (probe first), stopped.
    pub procs: Vec<Process>,
    /// Receive times per topic and stamp.
    pub probe: ProbeTimes,
    /// `ppt play`'s final counts.
    pub play_diag: Diag,
    /// Each node's final counts, by node name.
    pub node_diag: BTreeMap<String, Diag>,
}

impl Harness<'_> {
    /// Simulates `seconds` of the scenario with `agents` agents into `dir/bag`.
    pub fn simulate(&self, dir: &Path, agents: usize, seconds: f64) -> Result<PathBuf> {
        let bag = dir.join("bag");
        let sim = Command::new(self.ppt)
            .args(["sim", "--scenario", self.scenario, "--seed", "1"])
            .args(["--seconds", &seconds.to_string()])
            .args(["--agents", &agents.to_string()])
            .arg("--profile")
            .arg(self.profile)
            .args(["--default-detector", PROFILE_NAME, "--out"])
            .arg(&bag)
            .output()
            .context("running ppt sim")?;
        anyhow::ensure!(
            sim.status.success(),
            "ppt sim failed: {}",
            String::from_utf8_lossy(&sim.stderr)
        );
        Ok(bag)
    }

    /// Starts the probe and the pipeline with their logs in `dir`, then `ppt play bag` with
    /// `play_args` added (e.g. `--loop`).
    pub fn start(&self, dir: &Path, bag: &Path, play_args: &[&str]) -> Result<Running> {
        let depth = format!("qos_depth:={}", self.qos_depth);
        let csv = dir.join("probe.csv");
        let dataset = dir.join("dataset");
        let spec = LaunchSpec {
            ppt: self.ppt.to_path_buf(),
            params_file: None,
            params: vec![depth.clone()],
            env: [
                ("ROS_DOMAIN_ID", DOMAIN),
                ("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST"),
                // DDS warnings, but not RustDDS's line for every datagram above 1,500 bytes
                // (150,000 lines and 44 MB of logs a half hour at 300 agents, written by the
                // nodes being measured).
                (
                    "PPT_LOG",
                    "info,rustdds=warn,rustdds::network::udp_sender=error,ros2_client=warn",
                ),
                ("NO_COLOR", "1"),
            ]
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
            log_dir: Some(dir.to_path_buf()),
        };
        // The probe first, then the pipeline as the launch description starts it.
        let mut procs = vec![spec.start_node("probe", &[format!("output:={}", csv.display())])?];
        let mut per_node: Vec<(&str, String)> = vec![
            ("recorder", format!("output:={}", dataset.display())),
            ("detections", "use_sim_time:=true".into()),
        ];
        let models = dir.join("models");
        if self.trainer.is_some() {
            ppt_pipeline::trainer::init_registry(
                &models,
                self.model.unwrap_or(ppt_forecast::SHIPPED),
            )
            .with_context(|| format!("starting the registry {}", models.display()))?;
            per_node.push(("forecaster", format!("model:={}", models.display())));
            per_node.push(("recorder", "shard_seconds:=4.0".into()));
        } else if let Some(m) = self.model {
            per_node.push(("forecaster", format!("model:={m}")));
        }
        per_node.extend(
            self.forecaster_params
                .iter()
                .map(|p| ("forecaster", p.clone())),
        );
        procs.extend(spec.start_pipeline(&per_node)?);
        if let Some(extra) = self.trainer {
            let mut params = vec![
                format!("dataset:={}", dataset.display()),
                format!("models:={}", models.display()),
                "gate:=false".into(),
                "every_parts:=2".into(),
                "epochs:=20".into(),
                "poll_s:=0.5".into(),
            ];
            params.extend(extra.iter().cloned());
            procs.push(spec.start_node("trainer", &params)?);
        }
        let mut args: Vec<String> = [
            "play",
            &bag.display().to_string(),
            "--clock",
            "--topics",
            "/tf,/detections",
            "--wait-subscribers",
            "1",
            "--start-delay",
            "3",
        ]
        .iter()
        .chain(play_args)
        .map(|a| a.to_string())
        .collect();
        args.extend(["--".into(), "-p".into(), depth]);
        let play = spec.start("play", &args)?;
        Ok(Running {
            procs,
            play,
            csv,
            play_log: dir.join("play.log"),
        })
    }
}

impl Running {
    /// utime + stime of each process of [`Running::procs`] (0 for one that is gone).
    pub fn cpu_ticks(&self) -> Vec<u64> {
        self.procs
            .iter()
            .map(|p| cpu_ticks(p.child.id()).unwrap_or(0))
            .collect()
    }

    /// Each process's resident set size in kB (0 for one that is gone).
    pub fn rss_kb(&self) -> Vec<u64> {
        self.procs
            .iter()
            .map(|p| rss_kb(p.child.id()).unwrap_or(0))
            .collect()
    }

    /// After playback ended (`play_status`; `None`: it overran and is killed here): lets the
    /// last frames through, stops the nodes upstream first, and reads the probe and every
    /// process's final diagnostics line. Fails when playback or a node did not end cleanly.
    pub fn finish(mut self, play_status: Option<std::process::ExitStatus>) -> Result<Finished> {
        if play_status.is_none() {
            self.play.child.kill().ok();
            self.play.child.wait().ok();
        }
        std::thread::sleep(Duration::from_millis(1500));
        let pids: Vec<u32> = self.procs.iter().map(|p| p.child.id()).collect();
        let mut procs = std::mem::take(&mut self.procs);
        stop_order(&mut procs);
        let stop_errors = stop_in_order(&mut procs, Duration::from_secs(15));
        // Back in start order.
        procs.sort_by_key(|p| pids.iter().position(|&id| id == p.child.id()));
        match play_status {
            Some(s) if s.success() => {}
            other => bail!(
                "ppt play did not finish cleanly ({other:?}):\n{}",
                tail(&self.play_log)
            ),
        }
        anyhow::ensure!(stop_errors.is_empty(), "{}", stop_errors.join("\n"));
        let diag =
            |log: &Path| parse_diagnostics(&std::fs::read_to_string(log).unwrap_or_default());
        Ok(Finished {
            probe: read_probe(&self.csv)?,
            play_diag: diag(&self.play_log),
            node_diag: procs
                .iter()
                .map(|p| {
                    (
                        p.name.clone(),
                        p.log.as_deref().map(diag).unwrap_or_default(),
                    )
                })
                .collect(),
            procs,
        })
    }
}

/// One publisher -> subscriber link of the pipeline and the messages counted at both ends.
pub(crate) struct Link {
    /// `topic -> subscriber`.
    pub name: String,
    /// Published by the upstream process.
    pub sent: u64,
    /// Received by the subscriber.
    pub received: u64,
}

/// Every link of the pipeline (and to the probe), from the final diagnostics lines.
pub(crate) fn links(play: &Diag, nodes: &BTreeMap<String, Diag>) -> Vec<Link> {
    let get = |name: &str| nodes.get(name).cloned().unwrap_or_default();
    let (d, t, f) = (get("detections"), get("tracker"), get("forecaster"));
    let pairs: [(&Diag, &str, &str); 8] = [
        (play, T_DET, "detections"),
        (play, T_DET, "probe"),
        (&d, T_VALID, "tracker"),
        (&d, T_VALID, "probe"),
        (&t, T_TRACKS, "forecaster"),
        (&t, T_TRACKS, "recorder"),
        (&t, T_TRACKS, "probe"),
        (&f, T_PRED, "probe"),
    ];
    pairs
        .iter()
        .map(|(from, topic, to)| Link {
            name: format!("{topic} -> {to}"),
            sent: from.published.get(*topic).copied().unwrap_or(0),
            received: get(to).received.get(*topic).copied().unwrap_or(0),
        })
        .collect()
}

/// The working folder (`work`, or a fresh temporary one named after `bench`) with the bench
/// detector profile written into it; returns both paths.
pub(crate) fn prepare_work(work: Option<&Path>, bench: &str) -> Result<(PathBuf, PathBuf)> {
    let work = match work {
        Some(w) => w.to_path_buf(),
        None => std::env::temp_dir().join(format!("ppt-bench-{bench}-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("creating {}", work.display()))?;
    let profile = work.join(format!("{PROFILE_NAME}.toml"));
    std::fs::write(&profile, bench_profile())
        .with_context(|| format!("writing {}", profile.display()))?;
    Ok((work, profile))
}

/// Runs this same command again under `scripts/netns` (or `netns`), once.
pub(crate) fn reexec_in_netns(netns: Option<&Path>) -> Result<()> {
    if std::env::var_os(NETNS_MARK).is_some() {
        bail!("still not in a loopback-only network namespace after scripts/netns");
    }
    let netns = netns
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/netns"));
    anyhow::ensure!(
        netns.is_file(),
        "this host has network interfaces besides loopback and {} is missing: run the \
         command under scripts/netns",
        netns.display()
    );
    eprintln!(
        "ppt: re-running inside a loopback-only namespace ({})",
        netns.display()
    );
    let exe = std::env::current_exe().context("finding the ppt binary")?;
    let status = Command::new(&netns)
        .arg(exe)
        .args(std::env::args_os().skip(1))
        .env(NETNS_MARK, "1")
        .status()
        .with_context(|| format!("running {}", netns.display()))?;
    anyhow::ensure!(
        status.success(),
        "the command under {} failed ({status})",
        netns.display()
    );
    Ok(())
}

/// Resident set size of a process in kB (`VmRSS` of `/proc/PID/status`).
pub(crate) fn rss_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

/// Whether this process sees no network interface but loopback (`/proc/self/net/dev` lists
/// the interfaces of the calling process's namespace).
pub(crate) fn only_loopback() -> Result<bool> {
    let text =
        std::fs::read_to_string("/proc/self/net/dev").context("reading /proc/self/net/dev")?;
    Ok(text
        .lines()
        .skip(2)
        .filter_map(|l| l.split(':').next())
        .all(|name| name.trim() == "lo"))
}

/// The bench detector profile: `lidar_good` without range or occlusion limits.
fn bench_profile() -> String {
    BASE_PROFILE
        .lines()
        .map(|l| {
            let key = l.split('=').next().unwrap_or("").trim();
            match key {
                "max_range_m" | "recall_range_half_m" => format!("{key} = 100000.0"),
                "occlusion_half" => format!("{key} = 1.0"),
                "occlusion_width" => format!("{key} = 0.001"),
                _ => l.to_string(),
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Wall-clock time in ns since the Unix epoch (the probe's clock).
pub(crate) fn wall_ns() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .ok()
        .and_then(|d| i64::try_from(d.as_nanos()).ok())
        .unwrap_or(0)
}

/// utime + stime of a process, in clock ticks.
fn cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

fn clock_ticks_per_s() -> f64 {
    Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| {
            String::from_utf8_lossy(&o.stdout)
                .trim()
                .parse::<f64>()
                .ok()
        })
        .filter(|t| *t > 0.0)
        .unwrap_or(100.0)
}

/// Percent of one core each process used between `from` and `to` (wall ns), from the samples
/// nearest outside that window.
fn cpu_over(samples: &[(i64, Vec<u64>)], from: i64, to: i64) -> Vec<f64> {
    let start = samples
        .iter()
        .rev()
        .find(|(t, _)| *t <= from)
        .or(samples.first());
    let end = samples.iter().find(|(t, _)| *t >= to).or(samples.last());
    let (Some((t0, a)), Some((t1, b))) = (start, end) else {
        return Vec::new();
    };
    let secs = (t1 - t0) as f64 * 1e-9;
    let tick = clock_ticks_per_s();
    a.iter()
        .zip(b)
        .map(|(a, b)| {
            if secs > 0.0 {
                b.saturating_sub(*a) as f64 / tick / secs * 100.0
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// Probe CSV as topic -> stamp -> (first receive time, objects).
pub(crate) type ProbeTimes = BTreeMap<String, BTreeMap<i64, (i64, u64)>>;

fn read_probe(csv: &Path) -> Result<ProbeTimes> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut out = ProbeTimes::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (Some(topic), Some(Ok(stamp)), Some(Ok(recv))) = (
            f.first(),
            f.get(1).map(|s| s.parse::<i64>()),
            f.get(2).map(|s| s.parse::<i64>()),
        ) else {
            bail!("bad probe line {line:?}");
        };
        let objects = f.get(4).and_then(|s| s.parse().ok()).unwrap_or(0);
        out.entry(topic.to_string())
            .or_default()
            .entry(stamp)
            .or_insert((recv, objects));
    }
    Ok(out)
}

/// Mean objects per message the probe saw on `topic`.
fn mean_objects(probe: &ProbeTimes, topic: &str) -> f64 {
    match probe.get(topic) {
        Some(m) if !m.is_empty() => {
            m.values().map(|(_, n)| *n as f64).sum::<f64>() / m.len() as f64
        }
        _ => f64::NAN,
    }
}

pub(crate) fn quantile(sorted: &[f64], q: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * q).round() as usize;
    sorted.get(i).copied().unwrap_or(f64::NAN)
}

/// Counts of a final diagnostics line.
#[derive(Debug, Clone, Default)]
pub(crate) struct Diag {
    /// Messages received per topic.
    pub received: BTreeMap<String, u64>,
    /// Messages published per topic.
    pub published: BTreeMap<String, u64>,
    /// Stage call times (`NAME_p99_us=...`) of the stage counters.
    pub times_us: BTreeMap<String, u64>,
}

/// The last `diagnostics: received ...; published ...; dropped ...` line of a node's log.
fn parse_diagnostics(log: &str) -> Diag {
    let Some(line) = log
        .lines()
        .rev()
        .find_map(|l| l.split_once("diagnostics: ").map(|(_, r)| r))
    else {
        return Diag::default();
    };
    let mut d = Diag::default();
    for part in line.split(';') {
        let part = part.trim();
        let (map, rest) = if let Some(r) = part.strip_prefix("received") {
            (&mut d.received, r)
        } else if let Some(r) = part.strip_prefix("published") {
            (&mut d.published, r)
        } else {
            for kv in part.split_whitespace() {
                if let Some((k, v)) = kv.split_once('=') {
                    if let (true, Ok(v)) = (k.ends_with("_us"), v.parse()) {
                        d.times_us.insert(k.to_string(), v);
                    }
                }
            }
            continue;
        };
        for kv in rest.split_whitespace() {
            if let Some((k, v)) = kv.rsplit_once('=') {
                if let Ok(v) = v.parse() {
                    map.insert(k.to_string(), v);
                }
            }
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagnostics_line_is_parsed() {
        let log = "x\n2026 INFO node=tracker diagnostics: received /a=3 /b=1; published /tracks=2; dropped none; tracker: frames_in=3 step_p99_us=40\n";
        let d = parse_diagnostics(log);
        assert_eq!(d.received.get("/a"), Some(&3));
        assert_eq!(d.received.get("/b"), Some(&1));
        assert_eq!(d.published.get("/tracks"), Some(&2));
        assert_eq!(d.times_us.get("step_p99_us"), Some(&40));
    }

    #[test]
    fn bench_profile_parses_and_lifts_the_limits() {
        let p = ppt_sim::DetectorProfile::from_toml(&bench_profile(), "bench").unwrap();
        assert!(p.max_range_m > 1000.0);
    }

    #[test]
    fn cpu_ticks_of_this_process() {
        assert!(cpu_ticks(std::process::id()).is_some());
    }
}
