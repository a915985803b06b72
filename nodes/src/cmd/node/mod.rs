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
            for m in node.wait(Duration::from_millis(100)) {
                stage.on_message(&mut node, &m)?;
            }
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

fn node_err(e: ppt_ros::RosError) -> anyhow::Error {
    anyhow::Error::new(e)
}
