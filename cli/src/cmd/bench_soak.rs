//! `ppt bench soak`: the four nodes over DDS (private namespace), fed for `--minutes` by `ppt
//! play --loop` from one simulated drive that each repetition moves forward in time. It prints
//! what every link sent and received (lost = the difference), each process's resident memory
//! when playback starts and its peak in the first, second and last full window (every
//! per-second sample goes to `rss.csv`), and the end-to-end latency p99 of each window, then
//! judges the run against the goals of issue #16: nothing lost, each node's memory growing less
//! than 5 % after the first window (the warm-up; growth as [`trend_growth`] measures it, the
//! probe's shown, not judged), every full window's p99 within 20 % of their median.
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

/// Process name of the probe in [`Running::procs`](super::bench_pipeline::Running).
const PROBE: &str = "probe";
/// Growth of a node's RSS allowed after the first window ([`trend_growth`]).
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
            trainer: None,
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
        // Every sample, for a look at the curve (`t_ns,<process>...`, kB).
        let mut csv = format!("t_ns,{}\n", names.join(","));
        for (t, kb) in &rss {
            let kb: Vec<String> = kb.iter().map(u64::to_string).collect();
            csv.push_str(&format!("{t},{}\n", kb.join(",")));
        }
        std::fs::write(dir.join("rss.csv"), csv).context("writing rss.csv")?;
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
    /// Per process: name, RSS (kB) at the first sample, its peak in each window, and its
    /// growth after the first window ([`trend_growth`]).
    rss: Vec<(String, u64, Vec<u64>, f64)>,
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
        // Memory rises and falls with the drive (objects in view, open shards): each window's
        // peak is compared, not two samples that may fall at different phases of the loop.
        let mut peaks = vec![Vec::new(); names.len()];
        for (t, kb) in &rss {
            let w = ((t - t0).max(0) / window_ns.max(1)) as usize;
            for (i, &v) in kb.iter().enumerate() {
                let p: &mut Vec<u64> = &mut peaks[i];
                if p.len() <= w {
                    p.resize(w + 1, 0);
                }
                p[w] = p[w].max(v);
            }
        }
        let start = rss.first().map(|(_, v)| v.clone()).unwrap_or_default();
        let warm: Vec<&(i64, Vec<u64>)> =
            rss.iter().filter(|(t, _)| *t >= t0 + window_ns).collect();
        let trends: Vec<f64> = (0..names.len())
            .map(|i| {
                let points: Vec<(f64, f64)> = warm
                    .iter()
                    .filter_map(|(t, kb)| Some((*t as f64 * 1e-9, *kb.get(i)? as f64)))
                    .filter(|(_, kb)| *kb > 0.0)
                    .collect();
                trend_growth(&points)
            })
            .collect();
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
                .zip(peaks.into_iter().zip(trends))
                .map(|((i, n), (p, g))| (n, at(&start, i), p, g))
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
        // The first window is the warm-up (caches and histories filling). Memory rises and
        // falls with the drive (objects in view, shards filling and committed), so the growth
        // is the trend of every sample after the warm-up, not two samples at different phases;
        // the windows' peaks are shown beside it.
        println!(
            "{:<12}{:>10}{:>12}{:>12}{:>12}{:>9}",
            "RSS (MB)", "at start", "peak win 1", "peak win 2", "peak last", "growth"
        );
        for (name, start, peaks, growth) in &self.rss {
            let full = peaks.len().saturating_sub(1);
            let mb = |w: usize| peaks.get(w).map_or(f64::NAN, |&kb| kb as f64 / 1024.0);
            let growth = if full >= 3 { *growth } else { f64::NAN };
            println!(
                "{name:<12}{:>10.1}{:>12.1}{:>12.1}{:>12.1}{:>8.1}%",
                *start as f64 / 1024.0,
                mb(0),
                mb(1),
                mb(full.saturating_sub(1)),
                growth * 100.0
            );
            // The probe is the measurement, not a node of the pipeline: shown, not judged.
            if name != PROBE && (growth.is_nan() || growth >= RSS_GROWTH_GOAL) {
                missed.push(if growth.is_nan() {
                    format!("{name}: too few windows to judge memory (3 full ones needed)")
                } else {
                    format!(
                        "{name}: RSS grew {:.1}% after the first window",
                        growth * 100.0
                    )
                });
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
            "goals: nothing lost, every node's RSS growth after the first window below {:.0}%, \
             every full window's p99 within {:.0}% of their median: {}",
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

/// Relative growth over `points` (`(seconds, value)`): the least-squares line's rise from the
/// first to the last time, over its value at the first. A leak shows as a rising line; the
/// rise and fall of memory with a looped drive, and one-off spikes, average out. NaN with
/// fewer than two times.
fn trend_growth(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (Some(first), Some(last)) = (points.first(), points.last()) else {
        return f64::NAN;
    };
    let mean_t = points.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_v = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mean_t).powi(2)).sum();
    if sxx <= 0.0 {
        return f64::NAN;
    }
    let sxy: f64 = points.iter().map(|p| (p.0 - mean_t) * (p.1 - mean_v)).sum();
    let slope = sxy / sxx;
    let at = |t: f64| mean_v + slope * (t - mean_t);
    slope * (last.0 - first.0) / at(first.0)
}

#[cfg(test)]
mod tests {
    use super::trend_growth;

    #[test]
    fn trend_growth_sees_a_leak_through_a_looped_oscillation_and_spikes() {
        // 100 MB oscillating by 20 MB with a 120 s period, sampled each second for an hour,
        // with a 50 MB spike every 300 s: no growth (a line through a sine leans a little, by
        // about amplitude / (pi x periods) of the mean).
        let wave = |t: f64, leak: f64| {
            let spike = if t as u64 % 300 == 7 { 50.0 } else { 0.0 };
            100.0 + 20.0 * (t * std::f64::consts::TAU / 120.0).sin() + spike + leak * t
        };
        let flat: Vec<(f64, f64)> = (0..3600).map(|s| (s as f64, wave(s as f64, 0.0))).collect();
        assert!(trend_growth(&flat).abs() < 0.02, "{}", trend_growth(&flat));
        // The same with 10 MB more per hour: 10 % growth.
        let leak: Vec<(f64, f64)> = (0..3600)
            .map(|s| (s as f64, wave(s as f64, 10.0 / 3600.0)))
            .collect();
        let g = trend_growth(&leak);
        assert!((g - 0.10).abs() < 0.02, "{g}");
        assert!(trend_growth(&[(1.0, 5.0)]).is_nan());
        assert!(trend_growth(&[]).is_nan());
    }
}
