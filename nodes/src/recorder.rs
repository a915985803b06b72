//! `ppt node recorder`: `/tracks` in, the pseudo-labeled trajectory dataset out in rolling,
//! atomically committed parts of a Hive partition (the recorder stage `ppt run` uses), and optionally a rosbag2
//! bag of what it received (the tracks, and raw detections when a topic is given). SIGINT or
//! SIGTERM commits the open part and closes the bag; a crash loses at most the open part.

use std::path::PathBuf;

use anyhow::{Context, Result};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::{RosMessage, TypeInfo};
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, RosNode, SubId};
use ppt_rosbag::{BagWriter, TopicId, TopicInfo, WriterOptions};

use super::{node_err, stage_decls, stage_params, IdleStop, StageNode};
use ppt_pipeline::config::RecorderParams;
use ppt_pipeline::{RecorderConfig, RecorderStage};

/// The recorder stage as a node.
pub(super) struct RecorderNode {
    /// `None` once finished.
    stage: Option<RecorderStage>,
    tracks: SubId,
    detections: Option<SubId>,
    /// The bag of what was received, with the topic id of each subscription.
    bag: Option<(BagWriter, Vec<(SubId, TopicId)>)>,
    idle: IdleStop,
    bag_written: u64,
}

impl StageNode for RecorderNode {
    const NAME: &'static str = "recorder";

    fn params() -> Vec<ParamDecl> {
        stage_decls::<RecorderParams>()
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p: RecorderParams = stage_params(node.params())?;
        anyhow::ensure!(
            !p.output.is_empty(),
            "recorder needs -p output:=DATASET_DIR"
        );
        let tracker = ppt_pipeline::load_tracker_config(
            (!p.tracker_config.is_empty())
                .then(|| PathBuf::from(&p.tracker_config))
                .as_deref(),
        )?;
        let cfg = RecorderConfig::new(PathBuf::from(&p.output), &p, &tracker, &p.log)?;
        let stage =
            RecorderStage::open(cfg).with_context(|| format!("opening dataset {}", p.output))?;

        let q = qos::reliable(node.depth());
        let tracks = node
            .subscribe(&p.input_topic, TrackedObjects::INFO, &q)
            .map_err(node_err)?;
        let detections_topic = &p.detections_topic;
        let detections = if detections_topic.is_empty() {
            None
        } else {
            Some(
                node.subscribe(detections_topic, Detection3DArray::INFO, &q)
                    .map_err(node_err)?,
            )
        };
        let bag_dir = &p.bag;
        let bag = if bag_dir.is_empty() {
            None
        } else {
            let mut w = BagWriter::create(bag_dir, WriterOptions::default())
                .with_context(|| format!("creating bag {bag_dir}"))?;
            let mut ids = Vec::new();
            let subs = [(Some(tracks), TrackedObjects::INFO)]
                .into_iter()
                .chain([(detections, Detection3DArray::INFO)]);
            for (sub, info) in subs {
                let Some(sub) = sub else { continue };
                ids.push((sub, add_topic(&mut w, node.sub_topic(sub), info)?));
            }
            Some((w, ids))
        };
        Ok(Self {
            stage: Some(stage),
            tracks,
            detections,
            bag,
            idle: IdleStop::new(p.idle_timeout()?),
            bag_written: 0,
        })
    }

    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()> {
        if m.sub != self.tracks && Some(m.sub) != self.detections {
            return Ok(());
        }
        self.idle.saw_message();
        if m.sub == self.tracks {
            let Some(msg) = node.decode::<TrackedObjects>(m) else {
                return Ok(());
            };
            if let Some(stage) = self.stage.as_mut() {
                let parts = stage.parts_committed();
                stage.handle_tracks(&msg)?;
                if stage.parts_committed() > parts {
                    // The shard's rows were freed with the commit.
                    crate::release_memory();
                }
            }
        } else if node.decode::<Detection3DArray>(m).is_none() {
            // Counted as malformed by the decoder; not worth keeping in the bag either.
            return Ok(());
        }
        if let Some((writer, ids)) = self.bag.as_mut() {
            if let Some((_, id)) = ids.iter().find(|(s, _)| *s == m.sub) {
                let t = node
                    .now_ns()
                    .and_then(|t| u64::try_from(t).ok())
                    .unwrap_or(0);
                writer
                    .write(*id, t, &m.payload.0)
                    .context("writing to the bag")?;
                self.bag_written += 1;
            }
        }
        Ok(())
    }

    fn counters(&self) -> String {
        let stage = self
            .stage
            .as_ref()
            .map(|s| s.counters().to_string())
            .unwrap_or_default();
        if self.bag.is_some() {
            format!("recorder: {stage} bag_written={}", self.bag_written)
        } else {
            format!("recorder: {stage}")
        }
    }

    fn done(&self) -> bool {
        self.idle.done()
    }

    /// Commits the open part and closes the bag.
    fn finish(mut self, node: &mut RosNode) -> Result<()> {
        if let Some(stage) = self.stage.take() {
            let shards = stage.finish().context("committing the open part")?;
            node.info(&format!(
                "dataset: {} part(s) committed by this run",
                shards.len()
            ));
        }
        if let Some((w, _)) = self.bag.take() {
            let s = w.finish().context("finishing the bag")?;
            node.info(&format!("bag written: {s:?}"));
        }
        Ok(())
    }
}

fn add_topic(w: &mut BagWriter, topic: &str, info: TypeInfo) -> Result<TopicId> {
    let mut t = TopicInfo::new(topic, info.ros_type, info.definition);
    t.type_hash = Some(info.type_hash.to_string());
    w.add_topic(&t).with_context(|| format!("adding {topic}"))
}
