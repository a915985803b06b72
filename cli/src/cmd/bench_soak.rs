//! `ppt bench soak`: the four nodes over DDS (private namespace), fed for `--minutes` by `ppt
//! play --loop` from one simulated drive that each repetition moves forward in time. It prints
//! what every link sent and received (lost = the difference), each node's resident memory when
//! playback starts, after the first window and at the end, and the end-to-end latency p99 of
//! each window, then judges the run against the goals of issue #16: nothing lost, memory
//! growth below 5 % after the first window, every window's p99 within 20 % of the median
//! window's.
//!
//! The machinery (simulated bag, probe, nodes, diagnostics) is `ppt bench pipeline`'s.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Args;

use super::bench_pipeline::{
    links, only_loopback, prepare_work, quantile, reexec_in_netns, wall_ns, Finished, Harness,
    T_DET, T_PRED,
};

/// Arguments of `ppt bench soak`.
#[derive(Args)]
pub struct BenchSoakArgs {
    /// Minutes of playback.
    #[arg(long, default_value_t = 60.0)]
    minutes: f64,
    /// Simulated agents of the drive.
    #[arg(long, default_value_t = 300)]
    agents: usize,
    /// Seconds of the simulated drive that is looped.
    #[arg(long, default_value_t = 120.0)]
    drive_seconds: f64,
    /// Minutes per latency window.
    #[arg(long, default_value_t = 5.0)]
    window_minutes: f64,
    /// Scenario of the simulated drive.
    #[arg(long, default_value = "urban")]
    scenario: String,
    /// Forecaster: `default` (the shipped model), `cv` or a model folder [default: default].
    #[arg(long, value_name = "default|cv|DIR")]
    model: Option<String>,
    /// Keep-last depth of every reliable topic.
    #[arg(long, default_value_t = 100)]
    qos_depth: usize,
    /// Exit with an error when a goal is missed (for CI).
    #[arg(long)]
    check: bool,
    /// Working folder for the bag, logs, probe file and dataset (default: a fresh temporary
    /// folder, removed afterwards).
    #[arg(long)]
    work: Option<PathBuf>,
    /// The `scripts/netns` launcher to re-execute under (default: the workspace's).
    #[arg(long)]
    netns: Option<PathBuf>,
}

/// Memory growth allowed after the first window.
const RSS_GROWTH_GOAL: f64 = 0.05;
/// Spread of the windows' p99 allowed around their median.
const P99_SPREAD_GOAL: f64 = 0.20;

impl BenchSoakArgs {
    /// Runs the soak and prints its report.
    pub fn run(self) -> Result<()> {
        if !only_loopback()? {
            return reexec_in_netns(self.netns.as_deref());
        }
        for (name, v, min) in [
            ("--minutes", self.minutes, 0.1),
            ("--drive-seconds", self.drive_seconds, 5.0),
            ("--window-minutes", self.window_minutes, 0.05),
        ] {
            anyhow::ensure!(v.is_finite() && v >= min, "{name} must be at least {min}");
        }
        anyhow::ensure!(self.agents >= 1, "--agents must be at least 1");
        let (work, profile) = prepare_work(self.work.as_deref(), "soak")?;
        let ppt = std::env::current_exe().context("finding the ppt binary")?;
        let harness = Harness {
            ppt: &ppt,
            profile: &profile,
            scenario: &self.scenario,
            qos_depth: self.qos_depth,
            model: self.model.as_deref(),
            forecaster_params: &[],
        };
        let dir = work.join("soak");
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("clearing {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir)?;
        eprintln!(
            "bench soak: {} agents, {} min ({})",
            self.agents,
            self.minutes,
            dir.display()
        );
        let report = self
            .soak(&harness, &dir)
            .with_context(|| format!("soak (logs in {})", dir.display()))?;
        let missed = report.print(&self);
        if self.work.is_none() {
            std::fs::remove_dir_all(&work).ok();
        }
        anyhow::ensure!(
            !self.check || missed.is_empty(),
            "soak goals missed: {}",
            missed.join("; ")
        );
        Ok(())
    }

    fn soak(&self, harness: &Harness, dir: &Path) -> Result<Report> {
        let bag = harness.simulate(dir, self.agents, self.drive_seconds)?;
        let mut running = harness.start(dir, &bag, &["--loop"])?;
        let names: Vec<String> = running.procs.iter().map(|p| p.name.clone()).collect();
        let mut rss: Vec<(i64, Vec<u64>)> = Vec::new();
        // Playback starts after the subscribers matched and play's start delay; the soak's
        // minutes count from the first frame the probe writes.
        let csv = dir.join("probe.csv");
        let deadline = Instant::now() + Duration::from_secs(120);
        while std::fs::metadata(&csv).map_or(0, |m| m.len()) < 200 {
            anyhow::ensure!(
                Instant::now() < deadline,
                "no frame reached the probe within 2 minutes"
            );
            if let Some(s) = running.play.child.try_wait()? {
                anyhow::bail!("ppt play ended before playback started ({s})");
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let end = Instant::now() + Duration::from_secs_f64(self.minutes * 60.0);
        let play_status = loop {
            rss.push((wall_ns(), running.rss_kb()));
            if let Some(s) = running.play.child.try_wait()? {
                break Some(s);
            }
            if Instant::now() >= end {
                // SIGINT: play stops after the message in flight and waits for acknowledgments.
                // SAFETY: kill(2) on our own child's pid.
                unsafe { libc::kill(running.play.child.id() as i32, libc::SIGINT) };
                let stop_by = Instant::now() + Duration::from_secs(30);
                break loop {
                    if let Some(s) = running.play.child.try_wait()? {
                        break Some(s);
                    }
                    if Instant::now() > stop_by {
                        break None;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                };
            }
            std::thread::sleep(Duration::from_secs(1));
        };
        let finished = running.finish(play_status)?;
        Ok(Report::new(finished, names, rss, self.window_minutes))
    }
}

/// What the soak measured.
struct Report {
    /// `topic -> subscriber`, sent, received.
    links: Vec<(String, u64, u64)>,
    /// Distinct `/detections` stamps the probe saw, and how many of them had no forecast.
    frames: usize,
    frames_without_predictions: usize,
    /// Per process: name, RSS (kB) at the first sample, after the first window, at the end.
    rss: Vec<(String, u64, u64, u64)>,
    /// Per window: frames, end-to-end p99 (ms).
    windows: Vec<(usize, f64)>,
    /// Minutes of playback the probe saw.
    minutes: f64,
}

impl Report {
    fn new(f: Finished, names: Vec<String>, rss: Vec<(i64, Vec<u64>)>, window_min: f64) -> Self {
        let Finished {
            probe,
            play_diag,
            node_diag,
            ..
        } = f;
        let det = probe.get(T_DET).cloned().unwrap_or_default();
        let pred = probe.get(T_PRED).cloned().unwrap_or_default();
        let t0 = det.values().map(|(t, _)| *t).min().unwrap_or(0);
        let t1 = det.values().map(|(t, _)| *t).max().unwrap_or(t0);
        let window_ns = (window_min * 60e9) as i64;
        let mut per_window: Vec<Vec<f64>> = Vec::new();
        for (stamp, (recv, _)) in &det {
            let Some((out, _)) = pred.get(stamp) else {
                continue;
            };
            let w = ((recv - t0) / window_ns.max(1)) as usize;
            if per_window.len() <= w {
                per_window.resize(w + 1, Vec::new());
            }
            per_window[w].push((out - recv) as f64 * 1e-6);
        }
        let windows = per_window
            .into_iter()
            .map(|mut v| {
                v.sort_by(f64::total_cmp);
                (v.len(), quantile(&v, 0.99))
            })
            .collect();
        let first_window_end = t0 + window_ns;
        let sample_at = |t: i64| {
            rss.iter()
                .find(|(at, _)| *at >= t)
                .or(rss.last())
                .map(|(_, v)| v.clone())
                .unwrap_or_default()
        };
        let (start, warm, last) = (
            rss.first().map(|(_, v)| v.clone()).unwrap_or_default(),
            sample_at(first_window_end),
            // The last sample with every process still up.
            rss.iter()
                .rev()
                .find(|(_, v)| v.iter().all(|&kb| kb > 0))
                .map(|(_, v)| v.clone())
                .unwrap_or_default(),
        );
        let at = |v: &[u64], i: usize| v.get(i).copied().unwrap_or(0);
        Self {
            links: links(&play_diag, &node_diag)
                .into_iter()
                .map(|l| (l.name, l.sent, l.received))
                .collect(),
            frames: det.len(),
            frames_without_predictions: det.keys().filter(|s| !pred.contains_key(s)).count(),
            rss: names
                .into_iter()
                .enumerate()
                .map(|(i, n)| (n, at(&start, i), at(&warm, i), at(&last, i)))
                .collect(),
            windows,
            minutes: (t1 - t0) as f64 / 60e9,
        }
    }

    /// Prints the report; returns the goals it misses.
    fn print(&self, args: &BenchSoakArgs) -> Vec<String> {
        let mut missed = Vec::new();
        println!(
            "soak: {} agents, {:.1} min of playback ({} s {} drive looped, time moved forward each \
             repetition), forecaster {}, qos depth {}; {} frames, {} without predictions",
            args.agents,
            self.minutes,
            args.drive_seconds,
            args.scenario,
            args.model.as_deref().unwrap_or(ppt_forecast::SHIPPED),
            args.qos_depth,
            self.frames,
            self.frames_without_predictions
        );
        println!(
            "{:<36}{:>10}{:>10}{:>8}",
            "link", "sent", "received", "lost"
        );
        let mut lost_total = 0;
        for (name, sent, got) in &self.links {
            let lost = sent.saturating_sub(*got);
            lost_total += lost;
            println!("{name:<36}{sent:>10}{got:>10}{lost:>8}");
        }
        if lost_total > 0 || self.frames_without_predictions > 0 {
            missed.push(format!(
                "{lost_total} message(s) lost, {} frame(s) without predictions",
                self.frames_without_predictions
            ));
        }
        if self.links.iter().any(|(_, sent, _)| *sent == 0) {
            missed.push("a link carried no message".into());
        }
        println!(
            "{:<12}{:>12}{:>14}{:>12}{:>9}",
            "RSS (MB)", "at start", "after win 1", "at end", "growth"
        );
        for (name, start, warm, end) in &self.rss {
            let growth = if *warm > 0 {
                *end as f64 / *warm as f64 - 1.0
            } else {
                f64::NAN
            };
            println!(
                "{name:<12}{:>12.1}{:>14.1}{:>12.1}{:>8.1}%",
                *start as f64 / 1024.0,
                *warm as f64 / 1024.0,
                *end as f64 / 1024.0,
                growth * 100.0
            );
            if growth.is_nan() || growth >= RSS_GROWTH_GOAL {
                missed.push(format!(
                    "{name}: RSS grew {:.1}% after the first window",
                    growth * 100.0
                ));
            }
        }
        println!("{:<8}{:>10}{:>14}", "window", "frames", "e2e p99 (ms)");
        for (i, (n, p99)) in self.windows.iter().enumerate() {
            println!("{:<8}{n:>10}{p99:>14.2}", i + 1);
        }
        // Only full windows are judged: the last one is cut by the stop.
        let full: Vec<f64> = match self.windows.len() {
            0 | 1 => Vec::new(),
            n => self.windows[..n - 1].iter().map(|w| w.1).collect(),
        };
        if full.len() >= 2 {
            let mut sorted = full.clone();
            sorted.sort_by(f64::total_cmp);
            let median = quantile(&sorted, 0.5);
            let worst = full
                .iter()
                .map(|p| (p / median - 1.0).abs())
                .fold(0.0, f64::max);
            println!(
                "e2e p99 over {} full windows: median {median:.2} ms, farthest {:.0}% from it \
                 (goal {:.0}%)",
                full.len(),
                worst * 100.0,
                P99_SPREAD_GOAL * 100.0
            );
            if worst.is_nan() || worst > P99_SPREAD_GOAL {
                missed.push(format!(
                    "a window's p99 is {:.0}% from the median",
                    worst * 100.0
                ));
            }
        }
        println!(
            "goals: nothing lost, RSS growth after the first window below {:.0}%, every full \
             window's p99 within {:.0}% of their median: {}",
            RSS_GROWTH_GOAL * 100.0,
            P99_SPREAD_GOAL * 100.0,
            if missed.is_empty() {
                "met".to_string()
            } else {
                format!("missed ({})", missed.join("; "))
            }
        );
        missed
    }
}
