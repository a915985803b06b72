//! `ppt node echo`: records topics into a rosbag2 bag (payloads as received, log time = receive
//! wall time).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use ppt_ros::qos;
use ppt_ros::{Incoming, ParamDecl, ParameterValue, RosNode, SubId};
use ppt_rosbag::{BagWriter, TopicId, TopicInfo, WriterOptions};

use super::{node_err, StageNode};

/// Records topics into a bag.
pub(super) struct EchoNode {
    writer: Option<BagWriter>,
    topics: Vec<(SubId, TopicId)>,
    idle: Option<Duration>,
    last: Option<Instant>,
    written: u64,
}

impl StageNode for EchoNode {
    const NAME: &'static str = "echo";

    fn params() -> Vec<ParamDecl> {
        let strings =
            |v: &[&str]| ParameterValue::StringArray(v.iter().map(|s| s.to_string()).collect());
        vec![
            ParamDecl::new("topics", strings(&["/tracks"]), "topics to record"),
            ParamDecl::new(
                "types",
                strings(&["autoware_perception_msgs/msg/TrackedObjects"]),
                "ROS type of each topic",
            ),
            ParamDecl::new(
                "output",
                ParameterValue::String(String::new()),
                "bag directory to write (required)",
            ),
            ParamDecl::new(
                "idle_timeout_s",
                ParameterValue::Double(0.0),
                "stop after this long without messages once one arrived (0: run until signalled)",
            ),
        ]
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let out = p.string("output")?;
        anyhow::ensure!(!out.is_empty(), "echo needs -p output:=BAG_DIR");
        let topics = p.strings("topics")?;
        let types = p.strings("types")?;
        anyhow::ensure!(
            topics.len() == types.len(),
            "topics and types must have the same length"
        );
        let mut writer = BagWriter::create(out, WriterOptions::default())
            .with_context(|| format!("creating bag {out}"))?;
        let q = qos::reliable(node.depth());
        let mut ids = Vec::new();
        for (topic, ty) in topics.iter().zip(types) {
            let info = ppt_msgs::registry::lookup(ty)
                .with_context(|| format!("unknown message type {ty}"))?;
            let sub = node.subscribe(topic, info, &q).map_err(node_err)?;
            let mut t = TopicInfo::new(node.sub_topic(sub), info.ros_type, info.definition);
            t.type_hash = Some(info.type_hash.to_string());
            let id = writer
                .add_topic(&t)
                .with_context(|| format!("adding {topic}"))?;
            ids.push((sub, id));
        }
        let idle = p.double("idle_timeout_s")?;
        Ok(Self {
            writer: Some(writer),
            topics: ids,
            idle: (idle > 0.0 && idle.is_finite()).then(|| Duration::from_secs_f64(idle)),
            last: None,
            written: 0,
        })
    }

    fn on_message(&mut self, _node: &mut RosNode, m: &Incoming) -> Result<()> {
        let (Some(writer), Some((_, id))) = (
            self.writer.as_mut(),
            self.topics.iter().find(|(s, _)| *s == m.sub),
        ) else {
            return Ok(());
        };
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let t = u64::try_from(now.as_nanos()).unwrap_or(u64::MAX);
        writer
            .write(*id, t, &m.payload.0)
            .context("writing to the bag")?;
        self.written += 1;
        self.last = Some(Instant::now());
        Ok(())
    }

    fn counters(&self) -> String {
        format!("echo: written={}", self.written)
    }

    fn done(&self) -> bool {
        matches!((self.idle, self.last), (Some(idle), Some(last)) if last.elapsed() >= idle)
    }

    fn finish(mut self, node: &mut RosNode) -> Result<()> {
        if let Some(w) = self.writer.take() {
            let s = w.finish().context("finishing the bag")?;
            node.info(&format!("bag written: {s:?}"));
        }
        Ok(())
    }
}
