//! The pipeline's launch description, declared once: which nodes run, in which order they start
//! and stop, and how each is started (`ppt node NAME --ros-args ...` with a params file and
//! `-p` overrides). `ppt launch` (and so `launch_scripts/pipeline.sh`) and `ppt bench
//! pipeline` start the nodes from it.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// The pipeline's nodes in the order data flows through them. They start in the reverse order
/// (downstream first, so every subscriber exists when its publisher starts) and stop in this
/// order (upstream first, so the last frames drain through).
pub const PIPELINE: [&str; 4] = ["detections", "tracker", "forecaster", "recorder"];

/// How to start the nodes.
#[derive(Debug, Clone, Default)]
pub struct LaunchSpec {
    /// The `ppt` binary.
    pub ppt: PathBuf,
    /// Params file every node reads (`--params-file`).
    pub params_file: Option<PathBuf>,
    /// `NAME:=VALUE` overrides every node gets, after the file.
    pub params: Vec<String>,
    /// Environment variables of every process.
    pub env: Vec<(String, String)>,
    /// Folder for one `NAME.log` per process (stdout and stderr); `None`: inherit them.
    pub log_dir: Option<PathBuf>,
}

/// One process started from a [`LaunchSpec`]; killed when dropped while still running.
#[derive(Debug)]
pub struct Process {
    /// Node (or command) name.
    pub name: String,
    /// The process.
    pub child: Child,
    /// Its log file, when the spec has a log folder.
    pub log: Option<PathBuf>,
}

impl Drop for Process {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            self.child.kill().ok();
            self.child.wait().ok();
        }
    }
}

impl LaunchSpec {
    /// A `ppt` command named `name` (for its log file) with `args`, the spec's environment and
    /// output.
    pub fn command(&self, name: &str, args: &[String]) -> Result<(Command, Option<PathBuf>)> {
        let mut cmd = Command::new(&self.ppt);
        cmd.args(args).stdin(Stdio::null());
        for (k, v) in &self.env {
            cmd.env(k, v);
        }
        let log = match &self.log_dir {
            Some(dir) => {
                let path = dir.join(format!("{name}.log"));
                let file =
                    File::create(&path).with_context(|| format!("creating {}", path.display()))?;
                cmd.stdout(file.try_clone()?).stderr(file);
                Some(path)
            }
            None => None,
        };
        Ok((cmd, log))
    }

    /// Starts `ppt node NAME` with the params file, the common overrides, then `params`.
    pub fn start_node(&self, name: &str, params: &[String]) -> Result<Process> {
        let mut args = vec!["node".to_string(), name.to_string(), "--ros-args".into()];
        if let Some(f) = &self.params_file {
            args.extend(["--params-file".into(), f.display().to_string()]);
        }
        for p in self.params.iter().chain(params) {
            args.extend(["-p".into(), p.clone()]);
        }
        self.start(name, &args)
    }

    /// Starts `ppt ARGS` as the process `name`.
    pub fn start(&self, name: &str, args: &[String]) -> Result<Process> {
        let (mut cmd, log) = self.command(name, args)?;
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {name} ({})", self.ppt.display()))?;
        Ok(Process {
            name: name.to_string(),
            child,
            log,
        })
    }

    /// Starts the [`PIPELINE`] nodes downstream first, each with its entry of `params`
    /// (`(node, NAME:=VALUE)`).
    pub fn start_pipeline(&self, params: &[(&str, String)]) -> Result<Vec<Process>> {
        PIPELINE
            .iter()
            .rev()
            .map(|&name| {
                let own: Vec<String> = params
                    .iter()
                    .filter(|(n, _)| *n == name)
                    .map(|(_, p)| p.clone())
                    .collect();
                self.start_node(name, &own)
            })
            .collect()
    }
}

/// Stops `procs` in order: SIGTERM to each, then up to `grace` for it to finish its outputs
/// (SIGKILL after that). Returns one line per process that did not exit cleanly.
pub fn stop_in_order(procs: &mut [Process], grace: Duration) -> Vec<String> {
    let mut errors = Vec::new();
    for p in procs.iter_mut() {
        if let Err(e) = stop(p, grace) {
            errors.push(format!("{}: {e:#}", p.name));
        }
    }
    errors
}

/// Orders `procs` for stopping: the [`PIPELINE`] nodes upstream first, the others after.
pub fn stop_order(procs: &mut [Process]) {
    let rank = |n: &str| {
        PIPELINE
            .iter()
            .position(|p| *p == n)
            .unwrap_or(PIPELINE.len())
    };
    procs.sort_by_key(|p| rank(&p.name));
}

fn stop(p: &mut Process, grace: Duration) -> Result<()> {
    if p.child.try_wait()?.is_none() {
        // SAFETY: kill(2) with a child's pid and a signal number touches no memory of ours.
        let pid = libc::pid_t::try_from(p.child.id()).context("pid out of range")?;
        if unsafe { libc::kill(pid, libc::SIGTERM) } != 0 {
            bail!("SIGTERM failed: {}", std::io::Error::last_os_error());
        }
    }
    let deadline = Instant::now() + grace;
    loop {
        if let Some(s) = p.child.try_wait()? {
            return check(s, p.log.as_deref());
        }
        if Instant::now() > deadline {
            p.child.kill().ok();
            p.child.wait().ok();
            bail!(
                "did not stop within {} s of SIGTERM{}",
                grace.as_secs(),
                tail_of(p.log.as_deref())
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn check(s: ExitStatus, log: Option<&Path>) -> Result<()> {
    if s.success() {
        return Ok(());
    }
    bail!("exited with {s}{}", tail_of(log))
}

/// The last 20 lines of a log file (empty when unreadable).
pub fn tail(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(20)..].join("\n")
}

/// `:` and the log's tail on the next lines, for an error message (empty without a log).
fn tail_of(log: Option<&Path>) -> String {
    log.map(|l| format!(":\n{}", tail(l))).unwrap_or_default()
}
