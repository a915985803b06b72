//! `ppt node recorder`: `/tracks` in, the pseudo-labeled trajectory dataset out in rolling,
//! atomically committed shards (the recorder stage `ppt run` uses), and optionally a rosbag2
//! bag of what it received (the tracks, and raw detections when a topic is given). SIGINT or
//! SIGTERM commits the open shard and closes the bag; a crash loses at most the open shard.

use std::path::PathBuf;

use anyhow::{Context, Result};
use ppt_dataset::Provenance;
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::{RosMessage, TypeInfo};
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, ParameterValue, RosNode, SubId};
use ppt_rosbag::{BagWriter, TopicId, TopicInfo, WriterOptions};

use super::{node_err, IdleStop, StageNode};
use crate::stages::recorder::{RecorderConfig, RecorderStage};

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
        let s = |v: &str| ParameterValue::String(v.into());
        vec![
            ParamDecl::new(
                "input_topic",
                s("/tracks"),
                "tracks to record (autoware TrackedObjects in map)",
            ),
            ParamDecl::new(
                "output",
                s(""),
                "dataset folder of the shards (required; resumed when it exists)",
            ),
            ParamDecl::new(
                "shard_seconds",
                ParameterValue::Double(60.0),
                "seconds of stamps per committed shard",
            ),
            ParamDecl::new(
                "detector",
                s("primary"),
                "detector name of the tracks, for the rows' source and the provenance",
            ),
            ParamDecl::new(
                "tracker_config",
                s(""),
                "tracker TOML the tracks came from, for the provenance (empty: the shipped configs/tracker/ab3dmot.toml)",
            ),
            ParamDecl::new(
                "log",
                s("live"),
                "log column of the rows (ppt run writes the bag's name)",
            ),
            ParamDecl::new(
                "bag",
                s(""),
                "also write what was received to this rosbag2 folder (empty: no bag)",
            ),
            ParamDecl::new(
                "detections_topic",
                s(""),
                "raw detections (vision_msgs/Detection3DArray) to add to the bag (empty: none)",
            ),
            IdleStop::param(),
        ]
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let out = p.string("output")?;
        anyhow::ensure!(!out.is_empty(), "recorder needs -p output:=DATASET_DIR");
        let shard_s = p.double("shard_seconds")?;
        anyhow::ensure!(
            shard_s.is_finite() && shard_s > 0.0,
            "shard_seconds must be a positive number"
        );
        let tracker_config = p.string("tracker_config")?;
        let tracker = crate::cmd::track_bag::load_config(
            (!tracker_config.is_empty())
                .then(|| PathBuf::from(tracker_config))
                .as_deref(),
        )?;
        let detector = p.string("detector")?.to_string();
        let log = p.string("log")?.to_string();
        let stage = RecorderStage::open(RecorderConfig {
            out: PathBuf::from(out),
            shard_ns: (shard_s * 1e9) as i64,
            source: format!("{detector}+{}", tracker.name),
            log: log.clone(),
            provenance: Provenance {
                detector,
                tracker: tracker.name.clone(),
                tracker_config_hash: tracker.stable_hash(),
                source_bag: log,
                source_bag_sha256: String::new(),
                software_version: env!("CARGO_PKG_VERSION").into(),
            },
        })
        .with_context(|| format!("opening dataset {out}"))?;

        let q = qos::reliable(node.depth());
        let tracks = node
            .subscribe(p.string("input_topic")?, TrackedObjects::INFO, &q)
            .map_err(node_err)?;
        let detections_topic = p.string("detections_topic")?;
        let detections = if detections_topic.is_empty() {
            None
        } else {
            Some(
                node.subscribe(detections_topic, Detection3DArray::INFO, &q)
                    .map_err(node_err)?,
            )
        };
        let bag_dir = p.string("bag")?;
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
            idle: IdleStop::from_params(&p)?,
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
                stage.handle_tracks(&msg)?;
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

    /// Commits the open shard and closes the bag.
    fn finish(mut self, node: &mut RosNode) -> Result<()> {
        if let Some(stage) = self.stage.take() {
            let shards = stage.finish().context("committing the open shard")?;
            node.info(&format!(
                "dataset: {} shard(s) committed by this run",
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
