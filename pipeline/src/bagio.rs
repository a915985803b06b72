//! Typed access to rosbag2 bags: the bag layer deals in CDR bytes, this adds message types from
//! `ppt-msgs`, registering each topic with its schema and type hash on first use.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::{PipelineError, Result};
use ppt_geometry::StampNs;
use ppt_msgs::{cdr, RosMessage};
use ppt_rosbag::{BagSummary, BagWriter, RawMessage, TopicId, TopicInfo, WriterOptions};

/// Offered QoS for latched topics such as `/tf_static` (transient local, keep last 1), so that
/// `ros2 bag play` republishes them the way late subscribers expect: the bag layer's default
/// profile with those two settings changed.
pub fn latched_qos_yaml() -> String {
    ppt_rosbag::DEFAULT_QOS_YAML
        .replace("depth: 10", "depth: 1")
        .replace("durability: volatile", "durability: transient_local")
}

/// Bag options of the offline commands: chunks close by size only (no wall-clock interval), so
/// the same input gives the same file however fast the machine is.
pub fn offline_options() -> WriterOptions {
    WriterOptions {
        max_chunk_interval: None,
        ..WriterOptions::default()
    }
}

/// A bag writer that takes messages rather than bytes.
pub struct TypedBagWriter {
    inner: BagWriter,
    topics: BTreeMap<String, (TopicId, &'static str)>,
}

impl TypedBagWriter {
    /// Creates the bag directory `dir`.
    pub fn create(dir: &Path, options: WriterOptions) -> Result<Self> {
        let inner = BagWriter::create(dir, options).map_err(|source| PipelineError::Bag {
            what: format!("creating bag {}", dir.display()),
            source,
        })?;
        Ok(Self {
            inner,
            topics: BTreeMap::new(),
        })
    }

    /// Registers `topic` for `M` with a custom offered QoS (YAML), before its first message.
    pub fn add_topic_with_qos<M: RosMessage>(&mut self, topic: &str, qos: &str) -> Result<()> {
        self.register::<M>(topic, Some(qos.to_string())).map(|_| ())
    }

    fn register<M: RosMessage>(&mut self, topic: &str, qos: Option<String>) -> Result<TopicId> {
        if let Some((id, ros_type)) = self.topics.get(topic) {
            if *ros_type != M::ROS_TYPE {
                return Err(PipelineError::Message(format!(
                    "topic {topic} is {ros_type}, cannot also write {}",
                    M::ROS_TYPE
                )));
            }
            return Ok(*id);
        }
        let mut info = TopicInfo::new(topic, M::ROS_TYPE, M::definition());
        info.type_hash = Some(M::type_hash().to_string());
        info.qos = qos;
        let id = self
            .inner
            .add_topic(&info)
            .map_err(|source| PipelineError::Bag {
                what: format!("adding topic {topic}"),
                source,
            })?;
        self.topics.insert(topic.to_string(), (id, M::ROS_TYPE));
        Ok(id)
    }

    /// Writes one message with log time `stamp` (ns since the epoch; must not be negative).
    pub fn write<M: RosMessage>(&mut self, topic: &str, stamp: StampNs, msg: &M) -> Result<()> {
        let bytes = cdr::to_bytes(msg).map_err(|source| PipelineError::Cdr {
            what: format!("serializing {} for {topic}", M::ROS_TYPE),
            source,
        })?;
        self.write_cdr::<M>(topic, stamp, &bytes)
    }

    /// Writes one message already encoded as `M`'s CDR (a message copied from another bag),
    /// with log time `stamp`.
    pub fn write_cdr<M: RosMessage>(
        &mut self,
        topic: &str,
        stamp: StampNs,
        cdr: &[u8],
    ) -> Result<()> {
        let id = self.register::<M>(topic, None)?;
        let time = u64::try_from(stamp)
            .map_err(|_| PipelineError::Message(format!("negative stamp {stamp} on {topic}")))?;
        self.inner
            .write(id, time, cdr)
            .map_err(|source| PipelineError::Bag {
                what: format!("writing {topic}"),
                source,
            })
    }

    /// Closes the files and writes `metadata.yaml`.
    pub fn finish(self) -> Result<BagSummary> {
        let dir = self.inner.dir().to_path_buf();
        self.inner.finish().map_err(|source| PipelineError::Bag {
            what: format!("finishing bag {}", dir.display()),
            source,
        })
    }
}

/// Decodes a raw bag message as `M`, checking that the topic's type is `M`'s.
pub fn decode<M: RosMessage>(raw: &RawMessage) -> Result<M> {
    if &*raw.ros_type != M::ROS_TYPE {
        return Err(PipelineError::Message(format!(
            "topic {} holds {}, expected {}",
            raw.topic,
            raw.ros_type,
            M::ROS_TYPE
        )));
    }
    cdr::from_bytes(&raw.data).map_err(|source| PipelineError::Cdr {
        what: format!(
            "decoding {} at {} ns on {}",
            M::ROS_TYPE,
            raw.log_time_ns,
            raw.topic
        ),
        source,
    })
}
