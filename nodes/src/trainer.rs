//! `ppt node trainer`: the online trainer ([`ppt_pipeline::trainer`]) as a node. It watches the
//! recorder's dataset folder and writes the model registry that the forecaster follows; the
//! node gives it the parameters, the diagnostics line and signal handling (SIGINT/SIGTERM stop
//! a round under way and leave the registry as it was). It subscribes to a frame's first topic
//! (`pause_topic`, `/detections`) and last (`resume_topic`, `/predictions/model`) only to stop the
//! training process while a live frame is in flight: on two cores any process that keeps one
//! busy, even in the idle scheduling class, delays the live nodes' wake-ups
//! (docs/online.md).

use anyhow::{Context, Result};
use ppt_msgs::ppt_msgs::ModelVersion;
use ppt_msgs::RosMessage;
use ppt_pipeline::config::TrainerParams;
use ppt_pipeline::TrainerStage;
use ppt_ros::{qos, Incoming, ParamDecl, RosNode, SubId};

use super::{node_err, stage_decls, stage_params, StageNode};

/// The trainer as a node.
pub(super) struct TrainerNode {
    stage: TrainerStage,
    /// The frame's first and last topics, unless pausing is off.
    frames: Option<(SubId, SubId)>,
}

impl StageNode for TrainerNode {
    const NAME: &'static str = "trainer";

    fn params() -> Vec<ParamDecl> {
        stage_decls::<TrainerParams>()
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p: TrainerParams = stage_params(node.params())?;
        let ppt = std::env::current_exe().context("finding the ppt binary")?;
        let frames = if p.pause_topic.is_empty() {
            None
        } else {
            let info = ppt_msgs::registry::lookup(&p.pause_type).with_context(|| {
                format!(
                    "pause_type {:?} is not a message type ppt knows",
                    p.pause_type
                )
            })?;
            let q = qos::reliable(node.depth());
            let start = node.subscribe(&p.pause_topic, info, &q).map_err(node_err)?;
            let end = node
                .subscribe(&p.resume_topic, ModelVersion::INFO, &q)
                .map_err(node_err)?;
            Some((start, end))
        };
        Ok(Self {
            stage: TrainerStage::new(p, ppt)?,
            frames,
        })
    }

    /// A frame's first message pauses the training, its forecasts resume it (the messages
    /// are not decoded).
    fn on_message(&mut self, _node: &mut RosNode, m: &Incoming) -> Result<()> {
        match self.frames {
            Some((start, _)) if m.sub == start => self.stage.pause(),
            Some((_, end)) if m.sub == end => self.stage.resume(),
            _ => {}
        }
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
