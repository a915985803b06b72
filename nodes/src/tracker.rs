//! `ppt node tracker`: normalised detections and `/tf` in, `/tracks` (autoware TrackedObjects
//! in `map`) out.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::RosMessage;
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, RosNode, SubId, TypedPublisher};

use super::{node_err, stage_decls, stage_params, CallTimes, StageNode};
use ppt_pipeline::config::TrackerParams;
use ppt_pipeline::{DetectionFrame, TrackerStage};

/// The tracker stage as a node.
pub(super) struct TrackerNode {
    stage: TrackerStage,
    detector: String,
    detections: SubId,
    tf: SubId,
    output: TypedPublisher<TrackedObjects>,
    /// The markers publisher and the markers' lifetime, unless turned off.
    markers: super::Markers,
    /// Tracks left out of the markers, by reason.
    marker_drops: ppt_pipeline::Counters,
    conversion_drops: ppt_pipeline::Counters,
    step_times: CallTimes,
}

impl StageNode for TrackerNode {
    const NAME: &'static str = "tracker";

    fn params() -> Vec<ParamDecl> {
        stage_decls::<TrackerParams>()
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p: TrackerParams = stage_params(node.params())?;
        let cfg = ppt_pipeline::load_tracker_config(
            (!p.config.is_empty())
                .then(|| PathBuf::from(&p.config))
                .as_deref(),
        )?;
        let stage_cfg = p.stage_config();
        let q = qos::reliable(node.depth());
        let detections = node
            .subscribe(&p.input_topic, Detection3DArray::INFO, &q)
            .map_err(node_err)?;
        let tf = node
            .subscribe(&p.tf_topic, TFMessage::INFO, &q)
            .map_err(node_err)?;
        let output = node
            .publisher::<TrackedObjects>(&p.output_topic, &q)
            .map_err(node_err)?;
        let markers = super::marker_publisher(node, p.markers_output()?)?;
        Ok(Self {
            stage: TrackerStage::new(
                cfg,
                ppt_pipeline::load_calibration(&p.detector_profile)?,
                stage_cfg,
            )?,
            detector: p.detector.clone(),
            detections,
            tf,
            output,
            markers,
            marker_drops: Default::default(),
            conversion_drops: Default::default(),
            step_times: CallTimes::new("step"),
        })
    }

    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()> {
        let tracks = if m.sub == self.tf {
            match node.decode::<TFMessage>(m) {
                Some(tf) => {
                    let stage = &mut self.stage;
                    self.step_times.time_each(|| stage.handle_tf(&tf))
                }
                None => vec![],
            }
        } else if m.sub == self.detections {
            match node.decode::<Detection3DArray>(m) {
                Some(msg) => {
                    let (frame, drops) = DetectionFrame::from_msg(&self.detector, &msg);
                    if drops != Default::default() {
                        node.warn(&format!(
                            "invalid objects in normalised detections: {drops}"
                        ));
                        for reason in [
                            "non_finite",
                            "bad_orientation",
                            "unrecognised_class",
                            "no_class",
                            "zero_size",
                        ] {
                            self.conversion_drops.add(reason, drops.get(reason));
                        }
                    }
                    let stage = &mut self.stage;
                    self.step_times.time_each(|| stage.handle_detections(frame))
                }
                None => vec![],
            }
        } else {
            vec![]
        };
        self.publish(node, tracks)
    }

    fn counters(&self) -> String {
        format!(
            "tracker: {} {} {} {}",
            self.stage.counters(),
            self.conversion_drops,
            self.marker_drops,
            self.step_times
        )
    }

    /// Frames still waiting for a transform are placed with the last known pose and
    /// published, so stopping loses no frame.
    fn finish(mut self, node: &mut RosNode) -> Result<()> {
        let tracks = self.stage.finish();
        self.publish(node, tracks)?;
        if !self.output.raw().wait_for_acks(Duration::from_secs(2)) {
            node.warn("not every subscriber acknowledged the last tracks");
        }
        Ok(())
    }
}

impl TrackerNode {
    /// Logs the stage's notices and publishes each frame of tracks, then its markers.
    fn publish(&mut self, node: &mut RosNode, tracks: Vec<TrackedObjects>) -> Result<()> {
        for n in self.stage.take_notices() {
            node.warn(&n);
        }
        for t in tracks {
            node.publish(&self.output, &t).map_err(node_err)?;
            if let Some((publisher, lifetime_s)) = &self.markers {
                let ego = self
                    .stage
                    .map_from_base_at(ppt_pipeline::convert::stamp_of(&t.header.stamp));
                let markers = ppt_pipeline::markers::track_markers(
                    &t,
                    ego.as_ref(),
                    *lifetime_s,
                    &mut self.marker_drops,
                );
                node.publish(publisher, &markers).map_err(node_err)?;
            }
        }
        Ok(())
    }
}
