//! `ppt node NAME [--ros-args ...]`: one pipeline stage as a ROS 2 node (the glue lives in the
//! `ppt-nodes` crate).

use anyhow::Result;
use clap::Args;

/// Arguments of `ppt node`.
#[derive(Args)]
pub struct NodeArgs {
    /// Stage to run: detections, tracker, forecaster, recorder, trainer, echo or probe.
    pub name: String,
    /// Print the node's parameters with their defaults and exit.
    #[arg(long)]
    pub help_params: bool,
    /// ROS arguments: --ros-args -r from:=to -r __node:=NAME -r __ns:=/NS -p NAME:=VALUE
    /// --params-file FILE.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub ros_args: Vec<String>,
}

impl NodeArgs {
    /// Runs the node until SIGINT/SIGTERM (or until the stage says it is done).
    pub fn run(self) -> Result<()> {
        ppt_nodes::run(&self.name, self.help_params, &self.ros_args)
    }
}
