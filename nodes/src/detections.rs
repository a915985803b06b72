//! `ppt node detections`: validates and normalises detector outputs (several topics at once,
//! each tagged with its detector name) and republishes them on the pipeline topics.

use std::time::Duration;

use anyhow::Result;
use ppt_msgs::autoware_perception_msgs::DetectedObjects;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::RosMessage;
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, RosNode, SubId, TypedPublisher};

use super::{node_err, stage_decls, stage_params, StageNode};
use ppt_pipeline::config::{DetectionInput, DetectionsParams};
use ppt_pipeline::{DetectionsStage, InputFormat};

struct DetectionsInput {
    sub: SubId,
    detector: String,
    format: InputFormat,
    output: TypedPublisher<Detection3DArray>,
}

/// The detections stage as a node.
pub(super) struct DetectionsNode {
    stage: DetectionsStage,
    inputs: Vec<DetectionsInput>,
}

impl StageNode for DetectionsNode {
    const NAME: &'static str = "detections";

    fn params() -> Vec<ParamDecl> {
        stage_decls::<DetectionsParams>()
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p: DetectionsParams = stage_params(node.params())?;
        let q = qos::reliable(node.depth());
        let prefix = p.output_prefix.trim_end_matches('/').to_string();
        let mut inputs = Vec::new();
        for DetectionInput {
            topic,
            detector,
            format,
        } in p.inputs()?
        {
            let info = match format {
                InputFormat::Vision => Detection3DArray::INFO,
                InputFormat::Autoware => DetectedObjects::INFO,
            };
            let sub = node.subscribe(&topic, info, &q).map_err(node_err)?;
            let output = node
                .publisher::<Detection3DArray>(&format!("{prefix}/{detector}"), &q)
                .map_err(node_err)?;
            inputs.push(DetectionsInput {
                sub,
                detector,
                format,
                output,
            });
        }
        let cfg = p.stage_config()?;
        Ok(Self {
            stage: DetectionsStage::new(cfg),
            inputs,
        })
    }

    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()> {
        let Some(input) = self.inputs.iter().find(|i| i.sub == m.sub) else {
            return Ok(());
        };
        let now = node.now_ns();
        let frames = match input.format {
            InputFormat::Vision => match node.decode::<Detection3DArray>(m) {
                Some(msg) => self
                    .stage
                    .handle_detection_array(&input.detector, &msg, now),
                None => vec![],
            },
            InputFormat::Autoware => match node.decode::<DetectedObjects>(m) {
                Some(msg) => self
                    .stage
                    .handle_detected_objects(&input.detector, &msg, now),
                None => vec![],
            },
        };
        for f in frames {
            node.publish(&input.output, &f.to_msg()).map_err(node_err)?;
        }
        Ok(())
    }

    fn counters(&self) -> String {
        format!("detections: {}", self.stage.counters())
    }

    fn finish(self, node: &mut RosNode) -> Result<()> {
        for i in &self.inputs {
            if !i.output.raw().wait_for_acks(Duration::from_secs(2)) {
                node.warn(&format!(
                    "{}: not every subscriber acknowledged the last frames",
                    i.output.raw().topic()
                ));
            }
        }
        Ok(())
    }
}
