//! `ppt node NAME [--ros-args ...]`: one pipeline stage as a ROS 2 node. NAME picks the stage
//! (`detections`, `tracker`, `forecaster`, `recorder`; `echo`, which records topics into a bag;
//! `probe`, which logs when each stamped message arrived); each stage declares its parameters,
//! subscriptions and publishers in a [`StageNode`] impl in its own module here, so adding one
//! is a module and a match arm.

mod detections;
mod echo;
mod forecaster;
mod probe;
mod recorder;
mod tracker;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_ros::{Incoming, ParamDecl, RosArgs, RosEnv, RosNode};

/// Names `ppt node` accepts.
pub const NODE_NAMES: &str = "detections, tracker, forecaster, recorder, echo or probe";

/// Arguments of `ppt node`.
#[derive(Args)]
pub struct NodeArgs {
    /// Stage to run: detections, tracker, forecaster, recorder, echo or probe.
    pub name: String,
    /// Print the node's parameters with their defaults and exit.
    #[arg(long)]
    pub help_params: bool,
    /// ROS arguments: --ros-args -r from:=to -r __node:=NAME -r __ns:=/NS -p NAME:=VALUE
    /// --params-file FILE.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub ros_args: Vec<String>,
}

/// A stage run as a node.
trait StageNode: Sized {
    /// Default node name.
    const NAME: &'static str;
    /// Parameters besides the built-in ones.
    fn params() -> Vec<ParamDecl>;
    /// Subscribes and creates publishers.
    fn setup(node: &mut RosNode) -> Result<Self>;
    /// Handles one received payload.
    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()>;
    /// Handles what arrived since the last look, in arrival order: one by one unless the stage
    /// can do better with the whole batch (the forecaster only forecasts the newest frame).
    fn on_messages(&mut self, node: &mut RosNode, ms: &[Incoming]) -> Result<()> {
        ms.iter().try_for_each(|m| self.on_message(node, m))
    }
    /// Stage counters appended to the diagnostics line.
    fn counters(&self) -> String;
    /// Whether the node is done (e.g. the recorder went idle).
    fn done(&self) -> bool {
        false
    }
    /// Called once when the node stops.
    fn finish(self, _node: &mut RosNode) -> Result<()> {
        Ok(())
    }
}

impl NodeArgs {
    /// Runs the node until SIGINT/SIGTERM (or until the stage says it is done).
    pub fn run(self) -> Result<()> {
        match self.name.as_str() {
            "detections" => self.run_stage::<detections::DetectionsNode>(),
            "tracker" => self.run_stage::<tracker::TrackerNode>(),
            "forecaster" => self.run_stage::<forecaster::ForecasterNode>(),
            "recorder" => self.run_stage::<recorder::RecorderNode>(),
            "echo" => self.run_stage::<echo::EchoNode>(),
            "probe" => self.run_stage::<probe::ProbeNode>(),
            other => bail!("unknown node {other:?} ({NODE_NAMES})"),
        }
    }

    fn run_stage<S: StageNode>(&self) -> Result<()> {
        if self.help_params {
            for p in ppt_ros::node::builtin_params()
                .into_iter()
                .chain(S::params())
            {
                println!("{} = {:?}\n    {}", p.name, p.default, p.description);
            }
            return Ok(());
        }
        let args = RosArgs::parse(self.ros_args.iter().cloned())?;
        if !args.rest.is_empty() {
            bail!(
                "unexpected arguments {:?} (put ROS arguments after --ros-args)",
                args.rest
            );
        }
        let stop = stop_flag()?;
        let env = RosEnv::from_env()?;
        let mut node = RosNode::new(S::NAME, &S::params(), &args, &env)?;
        let mut stage = S::setup(&mut node)?;
        node.info(&format!(
            "{} started (domain {}, {:?})",
            node.names().fully_qualified(),
            env.domain_id,
            env.range
        ));
        while !stop.load(Ordering::SeqCst) && !stage.done() {
            let received = node.wait(Duration::from_millis(100));
            stage.on_messages(&mut node, &received)?;
            node.tick(&stage.counters());
        }
        node.log_diagnostics(&stage.counters());
        stage.finish(&mut node)?;
        node.info("stopped");
        Ok(())
    }
}

/// A flag raised by SIGINT or SIGTERM, so nodes finish their outputs before exiting.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    Ok(stop)
}

/// Ends a recording node once no message has arrived for `idle_timeout_s` after the first one
/// (0: run until signalled), so scripted runs stop by themselves when a bag finishes.
struct IdleStop {
    idle: Option<std::time::Duration>,
    last: Option<std::time::Instant>,
}

impl IdleStop {
    /// The `idle_timeout_s` parameter.
    fn param() -> ParamDecl {
        ParamDecl::new(
            "idle_timeout_s",
            ppt_ros::ParameterValue::Double(0.0),
            "stop after this long without messages once one arrived (0: run until signalled)",
        )
    }

    /// From the node's parameters.
    fn from_params(p: &ppt_ros::ParamSet) -> Result<Self> {
        let idle = p.double("idle_timeout_s")?;
        Ok(Self {
            idle: (idle > 0.0 && idle.is_finite()).then(|| Duration::from_secs_f64(idle)),
            last: None,
        })
    }

    /// Notes that a message arrived.
    fn saw_message(&mut self) {
        self.last = Some(std::time::Instant::now());
    }

    /// Whether the node has been idle long enough to stop.
    fn done(&self) -> bool {
        matches!((self.idle, self.last), (Some(idle), Some(last)) if last.elapsed() >= idle)
    }
}

/// The `topics` and `types` parameters of nodes that subscribe to a configurable list.
fn topic_list_params(topics: &[&str], types: &[&str], help: &'static str) -> [ParamDecl; 2] {
    let strings = |v: &[&str]| {
        ppt_ros::ParameterValue::StringArray(v.iter().map(|s| s.to_string()).collect())
    };
    [
        ParamDecl::new("topics", strings(topics), help),
        ParamDecl::new("types", strings(types), "ROS type of each topic"),
    ]
}

/// Subscribes to every topic of the `topics`/`types` parameters (reliable, the node's depth).
fn subscribe_topic_list(node: &mut RosNode) -> Result<Vec<(ppt_ros::SubId, ppt_msgs::TypeInfo)>> {
    let p = node.params().clone();
    let topics = p.strings("topics")?;
    let types = p.strings("types")?;
    anyhow::ensure!(
        topics.len() == types.len(),
        "topics and types must have the same length"
    );
    let q = ppt_ros::qos::reliable(node.depth());
    let mut subs = Vec::new();
    for (topic, ty) in topics.iter().zip(types) {
        let info =
            ppt_msgs::registry::lookup(ty).with_context(|| format!("unknown message type {ty}"))?;
        let sub = node.subscribe(topic, info, &q).map_err(node_err)?;
        subs.push((sub, info));
    }
    Ok(subs)
}

fn node_err(e: ppt_ros::RosError) -> anyhow::Error {
    anyhow::Error::new(e)
}

/// Durations of one kind of stage call (e.g. one tracker step), in 10 µs buckets up to 100 ms,
/// shown in the diagnostics line as `NAME_p50_us=.. NAME_p99_us=.. NAME_max_us=..`.
struct CallTimes {
    name: &'static str,
    buckets: Vec<u32>,
    count: u64,
    max_us: u64,
}

impl CallTimes {
    const BUCKET_US: u64 = 10;
    const BUCKETS: usize = 10_000;

    fn new(name: &'static str) -> Self {
        Self {
            name,
            buckets: vec![0; Self::BUCKETS],
            count: 0,
            max_us: 0,
        }
    }

    /// Times `f`, which returns one output per frame it completed, and records the duration
    /// shared out over those frames (a call that releases two buffered frames counts as two
    /// frames of half the time; one that only buffers records nothing).
    fn time_each<T>(&mut self, f: impl FnOnce() -> Vec<T>) -> Vec<T> {
        let start = std::time::Instant::now();
        let out = f();
        let total = u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
        if let Ok(n) = u64::try_from(out.len()) {
            for _ in 0..n {
                self.record(total / n.max(1));
            }
        }
        out
    }

    /// Times one call of `f`, which completes one frame.
    fn time<T>(&mut self, f: impl FnOnce() -> T) -> T {
        let start = std::time::Instant::now();
        let out = f();
        self.record(u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX));
        out
    }

    fn record(&mut self, us: u64) {
        let i = usize::try_from(us / Self::BUCKET_US)
            .unwrap_or(usize::MAX)
            .min(Self::BUCKETS - 1);
        self.buckets[i] += 1;
        self.count += 1;
        self.max_us = self.max_us.max(us);
    }

    /// Upper edge of the bucket holding quantile `q` (capped at the maximum seen).
    fn quantile_us(&self, q: f64) -> u64 {
        let rank = ((self.count as f64 * q).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, n) in self.buckets.iter().enumerate() {
            seen += u64::from(*n);
            if seen >= rank {
                return ((i as u64 + 1) * Self::BUCKET_US).min(self.max_us);
            }
        }
        self.max_us
    }
}

impl std::fmt::Display for CallTimes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.count == 0 {
            return Ok(());
        }
        let n = self.name;
        write!(
            f,
            "{n}_p50_us={} {n}_p99_us={} {n}_max_us={}",
            self.quantile_us(0.5),
            self.quantile_us(0.99),
            self.max_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn call_time_quantiles() {
        let mut t = CallTimes::new("step");
        assert_eq!(t.to_string(), "");
        for _ in 0..3 {
            t.time_each(|| vec![()]);
        }
        t.time_each(|| {
            std::thread::sleep(Duration::from_millis(6));
            vec![(), ()]
        });
        assert!(t.time_each(Vec::<()>::new).is_empty());
        assert_eq!(
            t.count, 5,
            "two frames released by one call, none by a buffering one"
        );
        let line = t.to_string();
        assert!(line.starts_with("step_p50_us="), "{line}");
        assert!(t.quantile_us(0.5) < 1_000, "{line}");
        assert!(
            t.quantile_us(1.0) >= 3_000 && t.quantile_us(1.0) == t.max_us,
            "{line}"
        );
    }
}
