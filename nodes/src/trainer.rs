//! `ppt node trainer`: the online trainer ([`ppt_pipeline::trainer`]) as a node. It subscribes
//! to nothing: it watches the recorder's dataset folder and writes the model registry that the
//! forecaster follows; the node gives it the parameters, the diagnostics line and signal
//! handling (SIGINT/SIGTERM stop a round under way and leave the registry as it was).

use anyhow::{Context, Result};
use ppt_pipeline::config::TrainerParams;
use ppt_pipeline::TrainerStage;
use ppt_ros::{Incoming, ParamDecl, RosNode};

use super::{stage_decls, stage_params, StageNode};

/// The trainer as a node.
pub(super) struct TrainerNode {
    stage: TrainerStage,
}

impl StageNode for TrainerNode {
    const NAME: &'static str = "trainer";

    fn params() -> Vec<ParamDecl> {
        stage_decls::<TrainerParams>()
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p: TrainerParams = stage_params(node.params())?;
        let ppt = std::env::current_exe().context("finding the ppt binary")?;
        Ok(Self {
            stage: TrainerStage::new(p, ppt)?,
        })
    }

    fn on_message(&mut self, _node: &mut RosNode, _m: &Incoming) -> Result<()> {
        Ok(())
    }

    fn on_tick(&mut self, node: &mut RosNode) -> Result<()> {
        if let Some(d) = self.stage.tick()? {
            node.info(&format!("trainer: {d}"));
        }
        Ok(())
    }

    fn counters(&self) -> String {
        format!("trainer: {} {}", self.stage.counters(), self.stage.report())
    }

    fn finish(mut self, _node: &mut RosNode) -> Result<()> {
        self.stage.stop();
        Ok(())
    }
}
