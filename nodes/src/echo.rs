//! `ppt node echo`: records topics into a rosbag2 bag (payloads as received, log time = receive
//! wall time).

use anyhow::{Context, Result};
use ppt_ros::{Incoming, ParamDecl, ParameterValue, RosNode, SubId};
use ppt_rosbag::{BagWriter, TopicId, TopicInfo, WriterOptions};

use super::{subscribe_topic_list, topic_list_params, IdleStop, StageNode};

/// Records topics into a bag.
pub(super) struct EchoNode {
    writer: Option<BagWriter>,
    topics: Vec<(SubId, TopicId)>,
    idle: IdleStop,
    written: u64,
}

impl StageNode for EchoNode {
    const NAME: &'static str = "echo";

    fn params() -> Vec<ParamDecl> {
        let mut params = topic_list_params(
            &["/tracks"],
            &["autoware_perception_msgs/msg/TrackedObjects"],
            "topics to record",
        )
        .to_vec();
        params.push(ParamDecl::new(
            "output",
            ParameterValue::String(String::new()),
            "bag directory to write (required)",
        ));
        params.push(IdleStop::param());
        params
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let out = p.string("output")?;
        anyhow::ensure!(!out.is_empty(), "echo needs -p output:=BAG_DIR");
        let mut writer = BagWriter::create(out, WriterOptions::default())
            .with_context(|| format!("creating bag {out}"))?;
        let mut ids = Vec::new();
        for (sub, info) in subscribe_topic_list(node)? {
            let mut t = TopicInfo::new(node.sub_topic(sub), info.ros_type, info.definition);
            t.type_hash = Some(info.type_hash.to_string());
            let id = writer
                .add_topic(&t)
                .with_context(|| format!("adding {}", node.sub_topic(sub)))?;
            ids.push((sub, id));
        }
        Ok(Self {
            writer: Some(writer),
            topics: ids,
            idle: IdleStop::from_params(&p)?,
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
        self.idle.saw_message();
        Ok(())
    }

    fn counters(&self) -> String {
        format!("echo: written={}", self.written)
    }

    fn done(&self) -> bool {
        self.idle.done()
    }

    fn finish(mut self, node: &mut RosNode) -> Result<()> {
        if let Some(w) = self.writer.take() {
            let s = w.finish().context("finishing the bag")?;
            node.info(&format!("bag written: {s:?}"));
        }
        Ok(())
    }
}
