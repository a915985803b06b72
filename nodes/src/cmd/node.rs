//! `ppt node NAME [--ros-args ...]`: one pipeline stage as a ROS 2 node. NAME picks the stage
//! (`detections`, `tracker`, or `echo`, which records topics into a bag); each stage declares
//! its parameters, subscriptions and publishers in a [`StageNode`] impl, so adding one is a
//! module and a match arm.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_msgs::autoware_perception_msgs::{DetectedObjects, TrackedObjects};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::RosMessage;
use ppt_ros::qos;
use ppt_ros::{
    Incoming, ParamDecl, ParameterValue, RosArgs, RosEnv, RosNode, SubId, TypedPublisher,
};
use ppt_rosbag::{BagWriter, TopicId, TopicInfo, WriterOptions};

use crate::stages::{
    DetectionFrame, DetectionsConfig, DetectionsStage, InputFormat, TrackerStage,
    TrackerStageConfig,
};

/// Arguments of `ppt node`.
#[derive(Args)]
pub struct NodeArgs {
    /// Stage to run: detections, tracker or echo.
    pub name: String,
    /// Print the node's parameters with their defaults and exit.
    #[arg(long)]
    pub help_params: bool,
    /// ROS arguments: --ros-args -r from:=to -r __node:=NAME -r __ns:=/NS -p NAME:=VALUE
    /// --params-file FILE.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub ros_args: Vec<String>,
}

/// A stage run as a node.
trait StageNode: Sized {
    /// Default node name.
    const NAME: &'static str;
    /// Parameters besides the built-in ones.
    fn params() -> Vec<ParamDecl>;
    /// Subscribes and creates publishers.
    fn setup(node: &mut RosNode) -> Result<Self>;
    /// Handles one received payload.
    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()>;
    /// Stage counters appended to the diagnostics line.
    fn counters(&self) -> String;
    /// Whether the node is done (e.g. the recorder went idle).
    fn done(&self) -> bool {
        false
    }
    /// Called once when the node stops.
    fn finish(self, _node: &mut RosNode) -> Result<()> {
        Ok(())
    }
}

impl NodeArgs {
    /// Runs the node until SIGINT/SIGTERM (or until the stage says it is done).
    pub fn run(self) -> Result<()> {
        match self.name.as_str() {
            "detections" => self.run_stage::<DetectionsNode>(),
            "tracker" => self.run_stage::<TrackerNode>(),
            "echo" => self.run_stage::<EchoNode>(),
            other => bail!("unknown node {other:?} (detections, tracker or echo)"),
        }
    }

    fn run_stage<S: StageNode>(&self) -> Result<()> {
        if self.help_params {
            for p in ppt_ros::node::builtin_params()
                .into_iter()
                .chain(S::params())
            {
                println!("{} = {:?}\n    {}", p.name, p.default, p.description);
            }
            return Ok(());
        }
        let args = RosArgs::parse(self.ros_args.iter().cloned())?;
        if !args.rest.is_empty() {
            bail!(
                "unexpected arguments {:?} (put ROS arguments after --ros-args)",
                args.rest
            );
        }
        let stop = stop_flag()?;
        let env = RosEnv::from_env()?;
        let mut node = RosNode::new(S::NAME, &S::params(), &args, &env)?;
        let mut stage = S::setup(&mut node)?;
        node.info(&format!(
            "{} started (domain {}, {:?})",
            node.names().fully_qualified(),
            env.domain_id,
            env.range
        ));
        while !stop.load(Ordering::SeqCst) && !stage.done() {
            for m in node.wait(Duration::from_millis(100)) {
                stage.on_message(&mut node, &m)?;
            }
            node.tick(&stage.counters());
        }
        node.log_diagnostics(&stage.counters());
        stage.finish(&mut node)?;
        node.info("stopped");
        Ok(())
    }
}

/// A flag raised by SIGINT or SIGTERM, so nodes finish their outputs before exiting.
fn stop_flag() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
        .context("installing the SIGINT/SIGTERM handler")?;
    Ok(stop)
}

fn node_err(e: ppt_ros::RosError) -> anyhow::Error {
    anyhow::Error::new(e)
}

// ----------------------------------------------------------------------------------------
// detections

struct DetectionsInput {
    sub: SubId,
    detector: String,
    format: InputFormat,
    output: TypedPublisher<Detection3DArray>,
}

struct DetectionsNode {
    stage: DetectionsStage,
    inputs: Vec<DetectionsInput>,
}

impl StageNode for DetectionsNode {
    const NAME: &'static str = "detections";

    fn params() -> Vec<ParamDecl> {
        let strings =
            |v: &[&str]| ParameterValue::StringArray(v.iter().map(|s| s.to_string()).collect());
        vec![
            ParamDecl::new("input_topics", strings(&["/detections"]), "detection topics to validate"),
            ParamDecl::new("input_detectors", strings(&["primary"]), "detector name of each input topic"),
            ParamDecl::new(
                "input_formats",
                strings(&["vision"]),
                "message type of each input: vision (Detection3DArray) or autoware (DetectedObjects)",
            ),
            ParamDecl::new(
                "output_prefix",
                ParameterValue::String("/detections/valid".into()),
                "valid detections of detector D are published on PREFIX/D (Detection3DArray)",
            ),
            ParamDecl::new("max_age_s", ParameterValue::Double(2.0), "drop frames older than this (0: no limit)"),
            ParamDecl::new("max_future_s", ParameterValue::Double(0.5), "drop frames stamped further ahead than this"),
            ParamDecl::new("keep_unknown_class", ParameterValue::Boolean(false), "keep class `unknown` detections"),
        ]
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let topics = p.strings("input_topics")?;
        let detectors = p.strings("input_detectors")?;
        let formats = p.strings("input_formats")?;
        if topics.len() != detectors.len() || topics.len() != formats.len() {
            bail!(
                "input_topics, input_detectors and input_formats must have the same length ({}, {}, {})",
                topics.len(),
                detectors.len(),
                formats.len()
            );
        }
        let q = qos::reliable(node.depth());
        let prefix = p.string("output_prefix")?.trim_end_matches('/').to_string();
        let mut inputs = Vec::new();
        for ((topic, detector), format) in topics.iter().zip(detectors).zip(formats) {
            let format: InputFormat = format.parse().map_err(anyhow::Error::msg)?;
            let info = match format {
                InputFormat::Vision => Detection3DArray::INFO,
                InputFormat::Autoware => DetectedObjects::INFO,
            };
            let sub = node.subscribe(topic, info, &q).map_err(node_err)?;
            let output = node
                .publisher::<Detection3DArray>(&format!("{prefix}/{detector}"), &q)
                .map_err(node_err)?;
            inputs.push(DetectionsInput {
                sub,
                detector: detector.clone(),
                format,
                output,
            });
        }
        let secs = |name: &str| -> Result<i64> {
            let s = p.double(name)?;
            anyhow::ensure!(
                s.is_finite() && s >= 0.0,
                "{name} must be a non-negative number"
            );
            Ok((s * 1e9) as i64)
        };
        let cfg = DetectionsConfig {
            max_age_ns: secs("max_age_s")?,
            max_future_ns: secs("max_future_s")?,
            keep_unknown_class: p.bool("keep_unknown_class")?,
        };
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

// ----------------------------------------------------------------------------------------
// tracker

struct TrackerNode {
    stage: TrackerStage,
    detector: String,
    detections: SubId,
    tf: SubId,
    output: TypedPublisher<TrackedObjects>,
    conversion_drops: crate::stages::Counters,
}

impl StageNode for TrackerNode {
    const NAME: &'static str = "tracker";

    fn params() -> Vec<ParamDecl> {
        let s = |v: &str| ParameterValue::String(v.into());
        vec![
            ParamDecl::new(
                "input_topic",
                s("/detections/valid/primary"),
                "normalised detections (Detection3DArray)",
            ),
            ParamDecl::new(
                "detector",
                s("primary"),
                "detector name of the input, for logs",
            ),
            ParamDecl::new("tf_topic", s("/tf"), "transforms (tf2_msgs/TFMessage)"),
            ParamDecl::new(
                "output_topic",
                s("/tracks"),
                "tracks (autoware TrackedObjects in map_frame)",
            ),
            ParamDecl::new(
                "config",
                s(""),
                "tracker TOML (empty: the shipped configs/tracker/ab3dmot.toml)",
            ),
            ParamDecl::new("map_frame", s("map"), "world frame of the tracks"),
            ParamDecl::new(
                "base_frame",
                s("base_link"),
                "vehicle frame of the detections",
            ),
            ParamDecl::new(
                "max_pending",
                ParameterValue::Integer(10),
                "frames that may wait for their transform before the last known pose is used",
            ),
        ]
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let config = p.string("config")?;
        let cfg = super::track_bag::load_config(
            (!config.is_empty())
                .then(|| PathBuf::from(config))
                .as_deref(),
        )?;
        let stage_cfg = TrackerStageConfig {
            map_frame: p.string("map_frame")?.to_string(),
            base_frame: p.string("base_frame")?.to_string(),
            max_pending: p.count("max_pending")?,
            ..TrackerStageConfig::default()
        };
        let q = qos::reliable(node.depth());
        let detections = node
            .subscribe(p.string("input_topic")?, Detection3DArray::INFO, &q)
            .map_err(node_err)?;
        let tf = node
            .subscribe(p.string("tf_topic")?, TFMessage::INFO, &q)
            .map_err(node_err)?;
        let output = node
            .publisher::<TrackedObjects>(p.string("output_topic")?, &q)
            .map_err(node_err)?;
        Ok(Self {
            stage: TrackerStage::new(cfg, stage_cfg)?,
            detector: p.string("detector")?.to_string(),
            detections,
            tf,
            output,
            conversion_drops: Default::default(),
        })
    }

    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()> {
        let tracks = if m.sub == self.tf {
            match node.decode::<TFMessage>(m) {
                Some(tf) => self.stage.handle_tf(&tf),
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
                    self.stage.handle_detections(frame)
                }
                None => vec![],
            }
        } else {
            vec![]
        };
        for n in self.stage.take_notices() {
            node.warn(&n);
        }
        for t in tracks {
            node.publish(&self.output, &t).map_err(node_err)?;
        }
        Ok(())
    }

    fn counters(&self) -> String {
        format!(
            "tracker: {} {}",
            self.stage.counters(),
            self.conversion_drops
        )
    }

    /// Frames still waiting for a transform are placed with the last known pose and
    /// published, so stopping loses no frame.
    fn finish(mut self, node: &mut RosNode) -> Result<()> {
        let tracks = self.stage.finish();
        for n in self.stage.take_notices() {
            node.warn(&n);
        }
        for t in tracks {
            node.publish(&self.output, &t).map_err(node_err)?;
        }
        if !self.output.raw().wait_for_acks(Duration::from_secs(2)) {
            node.warn("not every subscriber acknowledged the last tracks");
        }
        Ok(())
    }
}

// ----------------------------------------------------------------------------------------
// echo (recorder)

struct EchoNode {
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
