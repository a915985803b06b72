//! `ppt node forecaster`: `/tracks` (autoware TrackedObjects in `map`) in, `/predictions`
//! (autoware PredictedObjects, K paths per object with `confidence` = mode probability) out,
//! with a trained model or constant velocity, as `ppt run` does; after each frame, the model
//! version that forecast it on `/predictions/model` (ppt_msgs/ModelVersion).

use std::time::Duration;

use anyhow::Result;
use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::ppt_msgs::ModelVersion;
use ppt_msgs::RosMessage;
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, RosNode, SubId, TypedPublisher};

use super::{node_err, stage_decls, stage_params, CallTimes, StageNode};
use ppt_pipeline::config::ForecasterParams;
use ppt_pipeline::ForecasterStage;

/// The forecaster stage as a node.
pub(super) struct ForecasterNode {
    stage: ForecasterStage,
    tracks: SubId,
    output: TypedPublisher<PredictedObjects>,
    /// The publisher of each frame's model version, unless turned off.
    versions: Option<TypedPublisher<ModelVersion>>,
    /// The markers publisher and the markers' lifetime, unless turned off.
    markers: super::Markers,
    /// Forecasts left out of the markers, by reason.
    marker_drops: ppt_pipeline::Counters,
    forecast_times: CallTimes,
    publish_times: CallTimes,
    /// Forecast superseded frames too (the `every_frame` parameter).
    every_frame: bool,
}

impl StageNode for ForecasterNode {
    const NAME: &'static str = "forecaster";

    fn params() -> Vec<ParamDecl> {
        stage_decls::<ForecasterParams>()
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p: ForecasterParams = stage_params(node.params())?;
        let stage = ForecasterStage::from_params(&p)?;
        let q = qos::reliable(node.depth());
        let tracks = node
            .subscribe(&p.input_topic, TrackedObjects::INFO, &q)
            .map_err(node_err)?;
        let output = node
            .publisher::<PredictedObjects>(&p.output_topic, &q)
            .map_err(node_err)?;
        let versions = if p.model_topic.is_empty() {
            None
        } else {
            let publisher = node
                .publisher::<ModelVersion>(&p.model_topic, &q)
                .map_err(node_err)?;
            Some(publisher)
        };
        let markers = super::marker_publisher(node, p.markers_output()?)?;
        node.info(&format!(
            "forecasting with {} (model `{}`)",
            stage.describe(),
            p.model
        ));
        Ok(Self {
            stage,
            tracks,
            output,
            versions,
            markers,
            marker_drops: Default::default(),
            forecast_times: CallTimes::new("forecast"),
            publish_times: CallTimes::new("publish"),
            every_frame: p.every_frame,
        })
    }

    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()> {
        if m.sub != self.tracks {
            return Ok(());
        }
        let Some(msg) = node.decode::<TrackedObjects>(m) else {
            return Ok(());
        };
        let stage = &mut self.stage;
        for p in self.forecast_times.time_each(|| stage.handle_tracks(&msg)) {
            let output = &self.output;
            self.publish_times
                .time(|| node.publish(output, &p))
                .map_err(node_err)?;
            if let Some(publisher) = &self.versions {
                node.publish(publisher, &stage.version_msg(&p))
                    .map_err(node_err)?;
            }
            if let Some((publisher, lifetime_s)) = &self.markers {
                let markers = ppt_pipeline::markers::prediction_markers(
                    &p,
                    *lifetime_s,
                    &mut self.marker_drops,
                );
                node.publish(publisher, &markers).map_err(node_err)?;
            }
        }
        Ok(())
    }

    /// Frames of tracks that a newer one in the same batch supersedes (a burst faster than
    /// forecasting) only update the histories, counted as dropped `superseded`: a forecast of
    /// an old frame would be late, and forecasting every frame of a 10x burst would make each
    /// later one later still. With `every_frame` every frame is forecast.
    fn on_messages(&mut self, node: &mut RosNode, ms: &[Incoming]) -> Result<()> {
        let superseded = if self.every_frame {
            vec![false; ms.len()]
        } else {
            superseded(ms.iter().map(|m| m.sub), self.tracks)
        };
        for (m, old) in ms.iter().zip(superseded) {
            if !old {
                self.on_message(node, m)?;
            } else if let Some(msg) = node.decode::<TrackedObjects>(m) {
                self.stage.observe_tracks(&msg);
                node.diagnostics_mut().dropped("superseded", 1);
            }
        }
        Ok(())
    }

    fn counters(&self) -> String {
        format!(
            "forecaster: {} {} {} {} {}",
            self.stage.counters(),
            self.stage.model_report(),
            self.marker_drops,
            self.forecast_times,
            self.publish_times
        )
    }

    fn finish(self, node: &mut RosNode) -> Result<()> {
        if !self.output.raw().wait_for_acks(Duration::from_secs(2)) {
            node.warn("not every subscriber acknowledged the last predictions");
        }
        Ok(())
    }
}

/// For each message of a batch (by subscription), whether it is a frame on `tracks` that a
/// later one in the batch supersedes.
fn superseded(subs: impl Iterator<Item = SubId> + Clone, tracks: SubId) -> Vec<bool> {
    let newest = subs
        .clone()
        .enumerate()
        .filter(|(_, s)| *s == tracks)
        .last();
    subs.enumerate()
        .map(|(i, s)| s == tracks && newest.is_some_and(|(last, _)| i < last))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_older_frames_of_the_tracks_topic_are_superseded() {
        let (t, other) = (SubId(0), SubId(1));
        let flags = |subs: &[SubId]| superseded(subs.iter().copied(), t);
        assert_eq!(flags(&[t]), [false]);
        assert_eq!(flags(&[t, other, t, t]), [true, false, true, false]);
        assert_eq!(flags(&[other, other]), [false, false]);
        assert_eq!(flags(&[t, other]), [false, false]);
        assert!(flags(&[]).is_empty());
    }
}
