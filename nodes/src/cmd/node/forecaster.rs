//! `ppt node forecaster`: `/tracks` (autoware TrackedObjects in `map`) in, `/predictions`
//! (autoware PredictedObjects, K paths per object with `confidence` = mode probability) out,
//! with a trained model or constant velocity, as `ppt run` does.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::RosMessage;
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, ParameterValue, RosNode, SubId, TypedPublisher};

use super::{node_err, CallTimes, StageNode};
use crate::stages::forecaster::ForecasterStage;

/// The forecaster stage as a node.
pub(super) struct ForecasterNode {
    stage: ForecasterStage,
    tracks: SubId,
    output: TypedPublisher<PredictedObjects>,
    forecast_times: CallTimes,
    publish_times: CallTimes,
    /// Forecast superseded frames too (the `every_frame` parameter).
    every_frame: bool,
}

impl StageNode for ForecasterNode {
    const NAME: &'static str = "forecaster";

    fn params() -> Vec<ParamDecl> {
        let s = |v: &str| ParameterValue::String(v.into());
        vec![
            ParamDecl::new(
                "input_topic",
                s("/tracks"),
                "tracks (autoware TrackedObjects in map)",
            ),
            ParamDecl::new(
                "output_topic",
                s("/predictions"),
                "forecasts (autoware PredictedObjects)",
            ),
            ParamDecl::new(
                "model",
                s(""),
                "forecaster model folder from `ppt train` (empty: constant velocity)",
            ),
            ParamDecl::new(
                "modes",
                ParameterValue::Integer(0),
                "K: most paths per object, most probable first (0: every mode of the model, 1 for constant velocity)",
            ),
            ParamDecl::new(
                "horizon_s",
                ParameterValue::Double(0.0),
                "seconds of each path (0: the model's horizon, 3 s for constant velocity)",
            ),
            ParamDecl::new(
                "max_agents",
                ParameterValue::Integer(64),
                "most objects in one scene; frames with more are split into scenes of nearby objects",
            ),
            ParamDecl::new(
                "scenes_per_batch",
                ParameterValue::Integer(ppt_forecast::LIVE_SCENES_PER_BATCH as i64),
                "scenes per forward pass of the model",
            ),
            ParamDecl::new(
                "every_frame",
                ParameterValue::Boolean(false),
                "forecast every /tracks frame even when newer ones are waiting (replays that must match `ppt run`); by default a burst's superseded frames only extend the pasts",
            ),
            ParamDecl::new(
                "threads",
                ParameterValue::Integer(0),
                "threads forecasting a frame, this node's own included (0: every core); forecasts do not depend on it",
            ),
        ]
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let model = p.string("model")?;
        let mut stage = if model.is_empty() {
            ForecasterStage::constant_velocity()
        } else {
            ForecasterStage::from_model_dir(Path::new(model))
                .with_context(|| format!("loading model {model}"))?
        };
        let modes = p.count("modes")?;
        let horizon_s = p.double("horizon_s")?;
        anyhow::ensure!(
            horizon_s.is_finite() && horizon_s >= 0.0,
            "horizon_s must be a non-negative number"
        );
        let horizon_steps =
            (horizon_s > 0.0).then(|| ((horizon_s * stage.sample().hz).round() as usize).max(1));
        stage.set_output_limits((modes > 0).then_some(modes), horizon_steps)?;
        stage.set_max_agents(p.count("max_agents")?);
        stage.set_parallelism(p.count("scenes_per_batch")?, p.count("threads")?)?;
        let q = qos::reliable(node.depth());
        let tracks = node
            .subscribe(p.string("input_topic")?, TrackedObjects::INFO, &q)
            .map_err(node_err)?;
        let output = node
            .publisher::<PredictedObjects>(p.string("output_topic")?, &q)
            .map_err(node_err)?;
        node.info(&format!(
            "forecasting with {} ({} Hz, {} past / {} future steps)",
            if model.is_empty() {
                "constant velocity"
            } else {
                model
            },
            stage.sample().hz,
            stage.sample().past_steps,
            horizon_steps.unwrap_or(stage.sample().future_steps),
        ));
        Ok(Self {
            stage,
            tracks,
            output,
            forecast_times: CallTimes::new("forecast"),
            publish_times: CallTimes::new("publish"),
            every_frame: p.bool("every_frame")?,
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
            "forecaster: {} {} {}",
            self.stage.counters(),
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
