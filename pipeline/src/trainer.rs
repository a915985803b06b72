//! The `trainer`: closes the loop from the recorder's pseudo-labels back to the forecaster.
//!
//! Each round takes the parts the recorder committed since the last round, holds back the
//! newest `held_out_parts` of them, and finetunes the registry's live version on the rest plus
//! `replay_parts` older ones, in a child `ppt train --init LIVE --val-data HELD` process
//! (niced and in the idle scheduling class, with its own thread count and memory budget, and
//! stopped while a live frame is in flight, so the live nodes keep their cores; a crash or kill
//! of the training leaves the registry as it was). The gate then scores the
//! candidate and the live version on the held-out parts; only a candidate better by `margin`
//! becomes the next version ([`ppt_forecast::registry`]), which forecasters following the
//! registry pick up between frames. Every round is a line of the registry's `decisions.jsonl`,
//! which is also what a restarted trainer reads to know which parts it has used.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

use ppt_dataset::{list_dataset_tables, TrajectoryTable};
use ppt_forecast::registry::{now_unix, version_name, Registry, VersionRecord, DECISIONS_FILE};
use ppt_forecast::{
    build_scenes, evaluate, load_model, ModelChoice, ModelForecaster, SampleConfig,
};

use crate::config::TrainerParams;
use crate::error::{PipelineError, Result};
use crate::Counters;

/// A training process under way.
struct Round {
    number: u64,
    child: Child,
    candidate: PathBuf,
    parent: (u32, PathBuf),
    train: Vec<String>,
    held: Vec<String>,
    started: Instant,
    /// Since when the process is stopped for a live frame ([`TrainerStage::pause`]).
    paused: Option<Instant>,
}

/// The trainer's state between ticks.
pub struct TrainerStage {
    p: TrainerParams,
    ppt: PathBuf,
    registry: Registry,
    /// Parts trained on or held out by an earlier round.
    used: BTreeSet<String>,
    rounds: u64,
    round: Option<Round>,
    last_round: Instant,
    last_poll: Option<Instant>,
    counters: Counters,
}

fn err(what: impl std::fmt::Display) -> PipelineError {
    PipelineError::Trainer(what.to_string())
}

impl TrainerStage {
    /// Opens (or starts, from `init_model`) the registry; `ppt` is the binary that trains.
    /// Lowers this process's own niceness first (`nice`): the gate's scoring runs here, and it
    /// too must not take cycles from the live nodes. It stays in the normal scheduling class
    /// (the training process goes to the idle class) so that a pause is not delayed.
    pub fn new(p: TrainerParams, ppt: PathBuf) -> Result<Self> {
        lower_own_priority(p.nice);
        if !(p.max_pause_ms.is_finite() && p.max_pause_ms >= 0.0) {
            return Err(err(format!(
                "max_pause_ms {} must be a number of at least 0",
                p.max_pause_ms
            )));
        }
        if p.dataset.is_empty() || p.models.is_empty() {
            return Err(err("needs -p dataset:=DIR and -p models:=REGISTRY_DIR"));
        }
        if !(0.0..1.0).contains(&p.margin) || p.held_out_parts == 0 || p.every_parts < 2 {
            return Err(err(format!(
                "margin {} must be in [0, 1), held_out_parts at least 1, every_parts at least 2",
                p.margin
            )));
        }
        let root = PathBuf::from(&p.models);
        let registry = if Registry::is_registry(&root) {
            Registry::open(&root)
        } else {
            init_registry(&root, &p.init_model)
        }
        .map_err(|e| err(format!("registry {}: {e}", root.display())))?;
        // Candidates of a trainer that died are not versions.
        if let Ok(entries) = std::fs::read_dir(&root) {
            for e in entries.flatten() {
                if e.file_name().to_string_lossy().starts_with(".candidate-") {
                    let _ = std::fs::remove_dir_all(e.path());
                }
            }
        }
        let used = used_parts(&root);
        let rounds = count_rounds(&root);
        Ok(Self {
            p,
            ppt,
            registry,
            used,
            rounds,
            round: None,
            last_round: Instant::now(),
            last_poll: None,
            counters: Counters::default(),
        })
    }

    /// Rounds run, versions made, candidates rejected, failures.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// `live=vNNNN training=yes|no` for the diagnostics line.
    pub fn report(&self) -> String {
        let live = self
            .registry
            .current()
            .map_or_else(|_| "?".into(), |(n, _)| version_name(n));
        format!(
            "live={live} training={}",
            if self.round.is_some() { "yes" } else { "no" }
        )
    }

    /// Looks at the dataset (every `poll_s`) and at the training process: starts a round when
    /// one is due, finishes one whose process ended. Returns the decision of a finished round.
    pub fn tick(&mut self) -> Result<Option<serde_json::Value>> {
        let overdue = self
            .round
            .as_ref()
            .and_then(|r| r.paused)
            .is_some_and(|t| t.elapsed().as_secs_f64() * 1e3 >= self.p.max_pause_ms);
        if overdue {
            self.resume();
            self.counters.inc("pause_timeouts");
        }
        if let Some(round) = &mut self.round {
            let status = round
                .child
                .try_wait()
                .map_err(|e| err(format!("waiting: {e}")))?;
            let Some(status) = status else {
                return Ok(None);
            };
            let Some(round) = self.round.take() else {
                return Ok(None);
            };
            return self.finish(round, status).map(Some);
        }
        let due_poll = self
            .last_poll
            .is_none_or(|t| t.elapsed().as_secs_f64() >= self.p.poll_s);
        if !due_poll {
            return Ok(None);
        }
        self.last_poll = Some(Instant::now());
        self.maybe_start()?;
        Ok(None)
    }

    /// Runs rounds until `rounds` more have finished (for scripts and tests: `ppt models
    /// watch --rounds N`), polling every `poll_s`.
    pub fn run_rounds(&mut self, rounds: u64) -> Result<Vec<serde_json::Value>> {
        let mut out = Vec::new();
        while (out.len() as u64) < rounds {
            if let Some(d) = self.tick()? {
                out.push(d);
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        Ok(out)
    }

    fn maybe_start(&mut self) -> Result<()> {
        let (tables, _) = match list_dataset_tables(Path::new(&self.p.dataset)) {
            Ok(t) => t,
            Err(_) => return Ok(()), // nothing committed yet
        };
        // Newest last: by modification time where the part is a local file, else by name.
        let mut fresh: Vec<(Option<std::time::SystemTime>, String)> = tables
            .iter()
            .map(|t| t.name())
            .filter(|n| !self.used.contains(n))
            .map(|n| (std::fs::metadata(&n).and_then(|m| m.modified()).ok(), n))
            .collect();
        fresh.sort();
        let by_time = self.p.every_minutes > 0.0
            && self.last_round.elapsed().as_secs_f64() >= self.p.every_minutes * 60.0
            && fresh.len() > self.p.held_out_parts;
        if fresh.len() < self.p.every_parts.max(self.p.held_out_parts + 1) && !by_time {
            return Ok(());
        }
        let names: Vec<String> = fresh.into_iter().map(|(_, n)| n).collect();
        let split = names.len() - self.p.held_out_parts;
        let (new, held) = names.split_at(split);
        let mut train: Vec<String> = new.to_vec();
        // Replay: older parts, drawn from the round number.
        let older: Vec<&String> = self.used.iter().collect();
        if !older.is_empty() {
            let k = self.p.replay_parts.min(older.len());
            let start = (self.rounds as usize * 7919) % older.len();
            train.extend((0..k).map(|i| older[(start + i) % older.len()].clone()));
        }
        let parent = self
            .registry
            .current()
            .map_err(|e| err(format!("registry: {e}")))?;
        self.rounds += 1;
        let candidate = self.registry.root().join(format!(
            ".candidate-{:04}-{}",
            self.rounds,
            std::process::id()
        ));
        let idle = self.p.idle_class && which("chrt");
        let mut cmd = Command::new(if idle { "chrt" } else { "nice" });
        if idle {
            cmd.args(["--idle", "0", "nice"]);
        }
        cmd.arg("-n")
            .arg(self.p.nice.min(19).to_string())
            .arg(&self.ppt)
            .arg("train")
            .arg("--init")
            .arg(&parent.1)
            .arg("--data")
            .args(&train)
            .arg("--val-data")
            .args(held)
            .arg("--out")
            .arg(&candidate)
            .args(["--epochs", &self.p.epochs.max(1).to_string()])
            .args(["--lr", &self.p.lr.to_string()])
            .args(["--window-rows", &self.p.window_rows.max(1).to_string()])
            .args(["--seed", &self.rounds.to_string()])
            .env("RAYON_NUM_THREADS", self.p.threads.max(1).to_string())
            .env("CANDLE_NUM_THREADS", self.p.threads.max(1).to_string())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let child = cmd
            .spawn()
            .map_err(|e| err(format!("starting {} train: {e}", self.ppt.display())))?;
        tracing::info!(
            "trainer: round {} finetunes {} on {} parts ({} new, {} replayed), {} held out",
            self.rounds,
            version_name(parent.0),
            train.len(),
            new.len(),
            train.len() - new.len(),
            held.len()
        );
        self.counters.inc("rounds_started");
        self.used.extend(new.iter().cloned());
        self.used.extend(held.iter().cloned());
        self.round = Some(Round {
            number: self.rounds,
            child,
            candidate,
            parent,
            train,
            held: held.to_vec(),
            started: Instant::now(),
            paused: None,
        });
        Ok(())
    }

    fn finish(
        &mut self,
        mut round: Round,
        status: std::process::ExitStatus,
    ) -> Result<serde_json::Value> {
        self.last_round = Instant::now();
        let mut stderr = String::new();
        if let Some(mut e) = round.child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut stderr);
        }
        let mut decision = serde_json::json!({
            "round": round.number,
            "unix_s": now_unix(),
            "parent": round.parent.0,
            "trained_on": round.train,
            "held_out": round.held,
            "train_seconds": round.started.elapsed().as_secs_f64(),
        });
        let outcome = if status.success() {
            self.gate(&round)
        } else {
            let tail: Vec<&str> = stderr.lines().rev().take(3).collect();
            Err(err(format!(
                "training exited with {status}: {}",
                tail.into_iter().rev().collect::<Vec<_>>().join(" | ")
            )))
        };
        match outcome {
            Ok((cand, live)) => {
                let accept = !self.p.gate || cand < live * (1.0 - self.p.margin);
                decision["candidate_min_ade"] = cand.into();
                decision["live_min_ade"] = live.into();
                decision["accepted"] = accept.into();
                if accept {
                    let record = VersionRecord {
                        version: 0,
                        parent: Some(round.parent.0),
                        created_unix_s: now_unix(),
                        trained_on: round.train.clone(),
                        held_out: round.held.clone(),
                        min_ade: Some(cand),
                        parent_min_ade: Some(live),
                        note: format!(
                            "trainer round {}: {} epochs at lr {} x0.1{}",
                            round.number,
                            self.p.epochs,
                            self.p.lr,
                            if self.p.gate { "" } else { ", gate off" }
                        ),
                    };
                    let n = self
                        .registry
                        .commit(&round.candidate, record)
                        .map_err(|e| err(format!("committing the version: {e}")))?;
                    decision["version"] = n.into();
                    self.counters.inc("versions");
                    tracing::info!(
                        "trainer: round {}: {} live (held-out minADE6 {cand:.3} m against {live:.3} m)",
                        round.number,
                        version_name(n)
                    );
                } else {
                    self.counters.inc("rejected");
                    tracing::info!(
                        "trainer: round {}: candidate rejected (held-out minADE6 {cand:.3} m against the live {live:.3} m, margin {})",
                        round.number,
                        self.p.margin
                    );
                }
            }
            Err(e) => {
                decision["accepted"] = false.into();
                decision["error"] = e.to_string().into();
                self.counters.inc("rounds_failed");
                tracing::warn!("trainer: round {}: {e}", round.number);
            }
        }
        let _ = std::fs::remove_dir_all(&round.candidate);
        self.registry
            .log_decision(&decision)
            .map_err(|e| err(format!("logging the decision: {e}")))?;
        Ok(decision)
    }

    /// Held-out minADE6 of the candidate and of the live version, on the same scenes.
    fn gate(&self, round: &Round) -> Result<(f64, f64)> {
        let mut table = TrajectoryTable::default();
        for name in &round.held {
            let (t, _) = ppt_dataset::read_dataset_tree(Path::new(name))
                .map_err(|e| err(format!("reading held-out {name}: {e}")))?;
            table.extend(t);
        }
        table.merge_split_tracks();
        let score = |dir: &Path| -> Result<f64> {
            let (model, saved) =
                load_model(dir).map_err(|e| err(format!("loading {}: {e}", dir.display())))?;
            let sample = SampleConfig {
                stride: 1,
                ..saved.sample
            };
            let scenes = build_scenes(&table, &sample);
            let m = evaluate(
                &ModelForecaster {
                    model: &model,
                    sample,
                    batch_scenes: 32,
                    pool: None,
                },
                &scenes,
            )
            .map_err(|e| err(format!("scoring {}: {e}", dir.display())))?;
            if m.overall.count == 0 {
                return Err(err("the held-out parts have no forecasting target"));
            }
            Ok(m.overall.min_ade)
        };
        Ok((score(&round.candidate)?, score(&round.parent.1)?))
    }

    /// A live frame started: stops the training process (SIGSTOP) until [`Self::resume`], or
    /// until a [`Self::tick`] finds it paused for `max_pause_ms`. Nothing without a round.
    pub fn pause(&mut self) {
        if let Some(r) = self.round.as_mut().filter(|r| r.paused.is_none()) {
            signal(&r.child, libc::SIGSTOP);
            r.paused = Some(Instant::now());
            self.counters.inc("pauses");
        }
    }

    /// The frame's forecasts are out: the training process goes on (SIGCONT).
    pub fn resume(&mut self) {
        if let Some(r) = self.round.as_mut() {
            if r.paused.take().is_some() {
                signal(&r.child, libc::SIGCONT);
            }
        }
    }

    /// Stops a round under way (its process is killed; the registry is unchanged).
    pub fn stop(&mut self) {
        if let Some(mut round) = self.round.take() {
            let _ = round.child.kill();
            let _ = round.child.wait();
            let _ = std::fs::remove_dir_all(&round.candidate);
        }
    }
}

/// Starts a registry at `root` whose version 1 is the model `init` (`default` or a model folder).
pub fn init_registry(
    root: &Path,
    init: &str,
) -> std::result::Result<Registry, ppt_forecast::ForecastError> {
    let choice: ModelChoice = init.parse()?;
    let Some((model, saved)) = choice.load()? else {
        return Err(ppt_forecast::ForecastError::Data(
            "init_model `cv` is not a model to finetune; give `default` or a model folder".into(),
        ));
    };
    let tmp = tempfile::tempdir().map_err(|e| ppt_forecast::ForecastError::Data(e.to_string()))?;
    ppt_forecast::save_model(tmp.path(), &model, &saved)?;
    Registry::init(root, tmp.path(), &format!("version 1: {choice}"))
}

/// Sends `sig` to a child process (one that may have exited: then nothing happens).
fn signal(child: &Child, sig: libc::c_int) {
    let Ok(pid) = libc::pid_t::try_from(child.id()) else {
        return;
    };
    // SAFETY: kill(2) with the pid of our own child, not yet reaped (the `Child` is held).
    if unsafe { libc::kill(pid, sig) } != 0 {
        tracing::debug!("trainer: signal {sig}: {}", std::io::Error::last_os_error());
    }
}

/// Sets this process's niceness to `nice`; threads and children started afterwards inherit
/// it. Failures (a container that forbids it) are logged, not fatal.
fn lower_own_priority(nice: usize) {
    let nice = nice.min(19) as libc::c_int;
    // SAFETY: setpriority on the calling process (pid 0) with a valid value.
    unsafe {
        if libc::setpriority(libc::PRIO_PROCESS, 0, nice) != 0 {
            tracing::warn!("trainer: setpriority: {}", std::io::Error::last_os_error());
        }
    }
}

/// Whether `program` is on the `PATH`.
fn which(program: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|paths| std::env::split_paths(&paths).any(|d| d.join(program).is_file()))
}

/// Parts named by earlier rounds' decisions.
fn used_parts(root: &Path) -> BTreeSet<String> {
    let mut used = BTreeSet::new();
    let Ok(text) = std::fs::read_to_string(root.join(DECISIONS_FILE)) else {
        return used;
    };
    for line in text.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(line) else {
            continue;
        };
        for key in ["trained_on", "held_out"] {
            for n in v[key].as_array().into_iter().flatten() {
                if let Some(s) = n.as_str() {
                    used.insert(s.to_string());
                }
            }
        }
    }
    used
}

fn count_rounds(root: &Path) -> u64 {
    std::fs::read_to_string(root.join(DECISIONS_FILE)).map_or(0, |t| {
        t.lines().filter(|l| !l.trim().is_empty()).count() as u64
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{test_car, tracked_objects_msg, TrackedState};
    use crate::recorder::{RecorderConfig, RecorderStage};
    use nalgebra::Point3;
    use std::os::unix::fs::PermissionsExt;

    impl TrainerStage {
        /// Whether the training process is stopped for a frame.
        fn paused(&self) -> bool {
            self.round.as_ref().is_some_and(|r| r.paused.is_some())
        }
    }

    /// The state letter of process `pid` (`R`, `S`, `T` for stopped, ...), from /proc.
    fn state(pid: u32) -> char {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        // `pid (comm) S ...`: the state follows the command's closing parenthesis.
        let after = &stat[stat.rfind(')').unwrap() + 2..];
        after.chars().next().unwrap()
    }

    /// A round's process is stopped by `pause`, goes on with `resume` or after `max_pause_ms`,
    /// and nothing happens to a trainer without a round.
    #[test]
    fn a_pause_stops_the_training_process_until_the_frame_is_out() {
        let dir = tempfile::tempdir().unwrap();
        let dataset = dir.path().join("ds");
        let mut rec = RecorderStage::open(RecorderConfig {
            out: dataset.clone(),
            shard_ns: 1_000_000_000,
            source: "test".into(),
            log: "log".into(),
            provenance: Default::default(),
        })
        .unwrap();
        for k in 0..35i64 {
            let states: Vec<TrackedState> = (0..2u64)
                .map(|id| test_car(id, Point3::new(k as f64 * 0.1, id as f64, 0.8)))
                .collect();
            rec.handle_tracks(&tracked_objects_msg(k * 100_000_000, "map", &states))
                .unwrap();
        }
        drop(rec);
        // A stand-in for `ppt train` that only waits.
        let fake = dir.path().join("fake-ppt");
        std::fs::write(&fake, "#!/bin/sh\nexec sleep 30\n").unwrap();
        std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
        let p = TrainerParams {
            dataset: dataset.display().to_string(),
            models: dir.path().join("models").display().to_string(),
            every_parts: 2,
            nice: 0,
            idle_class: false,
            max_pause_ms: 300.0,
            ..TrainerParams::default()
        };
        let mut stage = TrainerStage::new(p, fake).unwrap();
        stage.pause();
        assert!(!stage.paused(), "no round, nothing to pause");
        stage.tick().unwrap();
        let pid = stage.round.as_ref().expect("a round started").child.id();
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert_eq!(state(pid), 'S');
        stage.pause();
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!(stage.paused());
        assert_eq!(state(pid), 'T', "stopped during the frame");
        stage.resume();
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert_eq!(state(pid), 'S', "going on after it");
        // A frame whose forecasts never come: the next tick after max_pause_ms resumes.
        stage.pause();
        stage.tick().unwrap();
        assert!(stage.paused(), "before max_pause_ms");
        std::thread::sleep(std::time::Duration::from_millis(350));
        stage.tick().unwrap();
        assert!(!stage.paused());
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert_eq!(state(pid), 'S');
        assert_eq!(stage.counters().get("pauses"), 2);
        assert_eq!(stage.counters().get("pause_timeouts"), 1);
        // Stopped processes are killed too.
        stage.pause();
        stage.stop();
        assert!(!std::path::Path::new(&format!("/proc/{pid}")).exists() || state(pid) == 'Z');
    }
}
