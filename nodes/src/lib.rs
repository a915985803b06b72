//! Node glue: each pipeline stage of `ppt-pipeline` as a ROS 2 node (`ppt node NAME
//! [--ros-args ...]`). NAME picks the stage (`detections`, `tracker`, `forecaster`,
//! `recorder`; `echo`, which records topics into a bag; `probe`, which logs when each stamped
//! message arrived); each stage declares its parameters, subscriptions and publishers in a
//! [`StageNode`] impl in its own module here, so adding one is a module and a match arm.

#![deny(missing_docs)]

mod detections;
mod echo;
mod forecaster;
pub mod launch;
mod probe;
mod recorder;
mod tracker;
mod trainer;

use std::sync::OnceLock;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use ppt_pipeline::config::{ParamValue, PipelineConfig, StageParams};
use ppt_ros::{Incoming, ParamDecl, RosArgs, RosEnv, RosNode};

/// How the binary, which chose the allocator, hands memory freed by the calling thread back to
/// the system ([`set_memory_release`]).
static MEMORY_RELEASE: OnceLock<fn()> = OnceLock::new();

/// Sets how [`release_memory`] hands freed memory back to the system (the binary that chose the
/// global allocator calls this once; later calls change nothing). Allocators keep freed memory
/// for reuse and return it only on later activity: after freeing a recorder shard, mimalloc 2
/// kept 20-50 MB of it resident for minutes at a time (`ppt bench soak`, docs/reliability.md).
pub fn set_memory_release(release: fn()) {
    let _ = MEMORY_RELEASE.set(release);
}

/// Hands what this thread freed back to the system, where the binary said how; called by a node
/// right after it freed much at once (the recorder after committing a shard), off the
/// per-frame path.
fn release_memory() {
    if let Some(release) = MEMORY_RELEASE.get() {
        release();
    }
}

/// Names `ppt node` accepts.
pub const NODE_NAMES: &str = "detections, tracker, forecaster, recorder, trainer, echo or probe";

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
    /// Handles what arrived since the last look, in arrival order: one by one unless the stage
    /// can do better with the whole batch (the forecaster only forecasts the newest frame).
    fn on_messages(&mut self, node: &mut RosNode, ms: &[Incoming]) -> Result<()> {
        ms.iter().try_for_each(|m| self.on_message(node, m))
    }
    /// Stage counters appended to the diagnostics line.
    fn counters(&self) -> String;
    /// Called on every 100 ms tick, between messages (the trainer's work is here).
    fn on_tick(&mut self, _node: &mut RosNode) -> Result<()> {
        Ok(())
    }
    /// Whether the node is done (e.g. the recorder went idle).
    fn done(&self) -> bool {
        false
    }
    /// Called once when the node stops.
    fn finish(self, _node: &mut RosNode) -> Result<()> {
        Ok(())
    }
}

/// The nodes `ppt node` runs, in pipeline order.
pub const NODES: [&str; 7] = [
    "detections",
    "tracker",
    "forecaster",
    "recorder",
    "trainer",
    "echo",
    "probe",
];

/// The parameters node `name` declares besides the built-in ones, or `None` for no such node.
pub fn node_params(name: &str) -> Option<Vec<ParamDecl>> {
    Some(match name {
        "detections" => detections::DetectionsNode::params(),
        "tracker" => tracker::TrackerNode::params(),
        "forecaster" => forecaster::ForecasterNode::params(),
        "recorder" => recorder::RecorderNode::params(),
        "trainer" => trainer::TrainerNode::params(),
        "echo" => echo::EchoNode::params(),
        "probe" => probe::ProbeNode::params(),
        _ => return None,
    })
}

/// Runs node `name` with the ROS arguments `ros_args` until SIGINT/SIGTERM (or until the stage
/// says it is done). With `help_params`, prints its parameters instead, with their defaults and
/// docs, as a params file (`all`: every node's, the text of `launch_scripts/params.yaml`).
pub fn run(name: &str, help_params: bool, ros_args: &[String]) -> Result<()> {
    if help_params {
        let text = if name == "all" {
            params_yaml(LAUNCH_VALUES)
        } else {
            let decls = node_params(name)
                .with_context(|| format!("unknown node {name:?} ({NODE_NAMES} or all)"))?;
            let mut all = ppt_ros::node::builtin_params();
            all.extend(decls);
            let mut out = String::new();
            yaml_section(&mut out, name, &all, &[]);
            out
        };
        // A reader that stops early (`| head`) is not an error.
        use std::io::Write;
        return match std::io::stdout().write_all(text.as_bytes()) {
            Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                Err(anyhow::Error::new(e).context("writing the parameters to stdout"))
            }
            _ => Ok(()),
        };
    }
    match name {
        "detections" => run_stage::<detections::DetectionsNode>(ros_args),
        "tracker" => run_stage::<tracker::TrackerNode>(ros_args),
        "forecaster" => run_stage::<forecaster::ForecasterNode>(ros_args),
        "recorder" => run_stage::<recorder::RecorderNode>(ros_args),
        "trainer" => run_stage::<trainer::TrainerNode>(ros_args),
        "echo" => run_stage::<echo::EchoNode>(ros_args),
        "probe" => run_stage::<probe::ProbeNode>(ros_args),
        other => bail!("unknown node {other:?} ({NODE_NAMES})"),
    }
}

/// Values of the shipped params file that differ from the defaults, for replaying bags with
/// `launch_scripts/`: (section, parameter, YAML value, why).
pub const LAUNCH_VALUES: &[(&str, &str, &str, &str)] = &[
    (
        "/**",
        "use_sim_time",
        "true",
        "the launchers replay bags with `ppt play --clock`",
    ),
    (
        "recorder",
        "output",
        "\"/tmp/ppt_dataset\"",
        "the launchers' default dataset folder",
    ),
];

/// Every node's parameters as one params file (`ros2 run --params-file` layout), the defaults
/// overridden by `values` (section, name, YAML value, why), each with its doc as a comment.
pub fn params_yaml(values: &[(&str, &str, &str, &str)]) -> String {
    let mut out = String::from(
        "# Parameters of the ppt pipeline nodes in the `ros2 run --params-file` layout, each with\n\
         # its documentation and default. Generated by `ppt node all --help-params` from the\n\
         # pipeline's configuration type; a test fails when this file and the type disagree.\n",
    );
    yaml_section(&mut out, "/**", &ppt_ros::node::builtin_params(), values);
    for name in NODES {
        if let Some(decls) = node_params(name) {
            yaml_section(&mut out, name, &decls, values);
        }
    }
    out
}

/// Appends `section: ros__parameters:` with one commented line per parameter.
fn yaml_section(
    out: &mut String,
    section: &str,
    decls: &[ParamDecl],
    values: &[(&str, &str, &str, &str)],
) {
    use std::fmt::Write as _;
    let _ = write!(out, "\n{section}:\n  ros__parameters:\n");
    for d in decls {
        let default = yaml_value(&d.default);
        let set = values
            .iter()
            .find(|(s, n, _, _)| *s == section && *n == d.name);
        for line in wrap(&d.description, 90) {
            let _ = writeln!(out, "    # {line}");
        }
        match set {
            Some((_, _, v, why)) => {
                let _ = writeln!(out, "    # (default {default}; here {why})");
                let _ = writeln!(out, "    {}: {v}", d.name);
            }
            None => {
                let _ = writeln!(out, "    {}: {default}", d.name);
            }
        }
    }
}

/// A parameter value as YAML text.
fn yaml_value(v: &ppt_ros::ParameterValue) -> String {
    use ppt_ros::ParameterValue as R;
    let quote = |s: &str| format!("{s:?}");
    match v {
        R::Boolean(b) => b.to_string(),
        R::Integer(i) => i.to_string(),
        R::Double(d) => format!("{d:?}"),
        R::String(s) => quote(s),
        R::StringArray(a) => format!(
            "[{}]",
            a.iter().map(|s| quote(s)).collect::<Vec<_>>().join(", ")
        ),
        other => format!("{other:?}"),
    }
}

/// `text` in lines of at most `width` characters, broken at spaces.
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split_whitespace() {
        match lines.last_mut() {
            Some(l) if l.len() + 1 + word.len() <= width => {
                l.push(' ');
                l.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

/// Runs a stage as a node on a current-thread tokio runtime: the stage loop and ros2-client's
/// spinner are tasks of this one thread (RustDDS keeps its own protocol threads), so the
/// spinner runs while the stage waits. The loop waits on the subscriptions
/// ([`RosNode::next`]), a 100 ms timer (the diagnostics line, the stage's `done`) and
/// SIGINT/SIGTERM, on which it stops gracefully: the stage finishes its outputs (the recorder
/// commits its open shard), then the node closes in order.
fn run_stage<S: StageNode>(ros_args: &[String]) -> Result<()> {
    let args = RosArgs::parse(ros_args.iter().cloned())?;
    if !args.rest.is_empty() {
        bail!(
            "unexpected arguments {:?} (put ROS arguments after --ros-args)",
            args.rest
        );
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    runtime.block_on(async {
        use tokio::signal::unix::{signal, SignalKind};
        let mut interrupt = signal(SignalKind::interrupt()).context("handling SIGINT")?;
        let mut terminate = signal(SignalKind::terminate()).context("handling SIGTERM")?;
        let env = RosEnv::from_env()?;
        let mut node = RosNode::new(S::NAME, &S::params(), &args, &env)?;
        let spinner = node.spinner().map(tokio::spawn);
        let mut stage = S::setup(&mut node)?;
        node.info(&format!(
            "{} started (domain {}, {:?})",
            node.names().fully_qualified(),
            env.domain_id,
            env.range
        ));
        let mut timer = tokio::time::interval(Duration::from_millis(100));
        timer.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        while !stage.done() {
            tokio::select! {
                biased;
                _ = interrupt.recv() => break,
                _ = terminate.recv() => break,
                received = node.next() => stage.on_messages(&mut node, &received)?,
                _ = timer.tick() => stage.on_tick(&mut node)?,
            }
            node.tick(&stage.counters());
        }
        node.log_diagnostics(&stage.counters());
        stage.finish(&mut node)?;
        node.info("stopped");
        node.close(spinner).await;
        Ok(())
    })
}

/// Ends a recording node once no message has arrived for `idle_timeout_s` after the first one
/// (0: run until signalled), so scripted runs stop by themselves when a bag finishes.
struct IdleStop {
    idle: Option<std::time::Duration>,
    last: Option<std::time::Instant>,
}

impl IdleStop {
    /// The `idle_timeout_s` parameter.
    fn param() -> ParamDecl {
        ParamDecl::new(
            "idle_timeout_s",
            ppt_ros::ParameterValue::Double(0.0),
            "stop after this long without messages once one arrived (0: run until signalled)",
        )
    }

    /// Stops `idle` after the last message (`None`: never).
    fn new(idle: Option<Duration>) -> Self {
        Self { idle, last: None }
    }

    /// From the node's parameters.
    fn from_params(p: &ppt_ros::ParamSet) -> Result<Self> {
        let idle = p.double("idle_timeout_s")?;
        Ok(Self::new(
            (idle > 0.0 && idle.is_finite()).then(|| Duration::from_secs_f64(idle)),
        ))
    }

    /// Notes that a message arrived.
    fn saw_message(&mut self) {
        self.last = Some(std::time::Instant::now());
    }

    /// Whether the node has been idle long enough to stop.
    fn done(&self) -> bool {
        matches!((self.idle, self.last), (Some(idle), Some(last)) if last.elapsed() >= idle)
    }
}

/// The `topics` and `types` parameters of nodes that subscribe to a configurable list.
fn topic_list_params(topics: &[&str], types: &[&str], help: &'static str) -> [ParamDecl; 2] {
    let strings = |v: &[&str]| {
        ppt_ros::ParameterValue::StringArray(v.iter().map(|s| s.to_string()).collect())
    };
    [
        ParamDecl::new("topics", strings(topics), help),
        ParamDecl::new("types", strings(types), "ROS type of each topic"),
    ]
}

/// Subscribes to every topic of the `topics`/`types` parameters (reliable, the node's depth).
fn subscribe_topic_list(node: &mut RosNode) -> Result<Vec<(ppt_ros::SubId, ppt_msgs::TypeInfo)>> {
    let p = node.params().clone();
    let topics = p.strings("topics")?;
    let types = p.strings("types")?;
    anyhow::ensure!(
        topics.len() == types.len(),
        "topics and types must have the same length"
    );
    let q = ppt_ros::qos::reliable(node.depth());
    let mut subs = Vec::new();
    for (topic, ty) in topics.iter().zip(types) {
        let info =
            ppt_msgs::registry::lookup(ty).with_context(|| format!("unknown message type {ty}"))?;
        let sub = node.subscribe(topic, info, &q).map_err(node_err)?;
        subs.push((sub, info));
    }
    Ok(subs)
}

/// The ROS parameter declarations of a stage: its [`StageParams`] fields with their defaults
/// and docs.
fn stage_decls<P: StageParams>() -> Vec<ParamDecl> {
    P::default()
        .fields()
        .into_iter()
        .map(|f| ParamDecl::new(f.name, ros_value(f.value), f.doc))
        .collect()
}

/// The trainer's parameters from `NAME:=VALUE` overrides, resolved as `ppt node trainer`
/// resolves `-p` (YAML values, unknown names refused): for `ppt models watch`, the same rounds
/// without DDS.
pub fn trainer_params(overrides: &[String]) -> Result<ppt_pipeline::config::TrainerParams> {
    let pairs: Vec<(String, String)> = overrides
        .iter()
        .map(|kv| {
            kv.split_once(":=")
                .map(|(k, v)| (k.to_string(), v.to_string()))
                .with_context(|| format!("-p {kv}: expected NAME:=VALUE"))
        })
        .collect::<Result<_>>()?;
    let none: [&std::path::Path; 0] = [];
    let set = ppt_ros::ParamSet::resolve(
        &stage_decls::<ppt_pipeline::config::TrainerParams>(),
        "/trainer",
        &none,
        &pairs,
    )?;
    stage_params(&set)
}

/// A stage's parameters from the node's resolved ROS parameters.
fn stage_params<P: StageParams>(p: &ppt_ros::ParamSet) -> Result<P> {
    let mut out = P::default();
    let names: Vec<&str> = out.fields().iter().map(|f| f.name).collect();
    for (name, value) in p.iter().filter(|(n, _)| names.contains(n)) {
        let v = param_value(value).with_context(|| format!("parameter {name}"))?;
        out.set(name, &v)?;
    }
    Ok(out)
}

/// A pipeline parameter value as a ROS one.
fn ros_value(v: ParamValue) -> ppt_ros::ParameterValue {
    use ppt_ros::ParameterValue as R;
    match v {
        ParamValue::Bool(b) => R::Boolean(b),
        ParamValue::Int(i) => R::Integer(i),
        ParamValue::Double(d) => R::Double(d),
        ParamValue::String(s) => R::String(s),
        ParamValue::Strings(s) => R::StringArray(s),
    }
}

/// Parameters that only a node over DDS has (the `/**` section and transport settings), and
/// the recorder's output and log column, which `ppt run` derives from `--out` and the bag.
fn node_only(stage: &str, name: &str) -> bool {
    const RECORDER: [&str; 5] = ["bag", "detections_topic", "idle_timeout_s", "output", "log"];
    ppt_ros::node::builtin_params()
        .iter()
        .any(|d| d.name == name)
        || (stage == "recorder" && RECORDER.contains(&name))
}

/// The pipeline configuration for the in-process commands (`ppt run`, `ppt track BAG`):
/// defaults, then the stages' sections of the nodes' params file `params_file`, read as a
/// node reads it (`/**` sections included).
pub fn pipeline_config(params_file: Option<&std::path::Path>) -> Result<PipelineConfig> {
    let mut cfg = PipelineConfig::default();
    let Some(path) = params_file else {
        return Ok(cfg);
    };
    for stage in PipelineConfig::STAGES {
        let values = ppt_ros::params::params_from_file(path, &format!("/{stage}"))
            .with_context(|| format!("reading {}", path.display()))?;
        for (name, yaml) in values {
            if node_only(stage, &name) {
                continue;
            }
            let v = ppt_ros::params::value_of_yaml(&yaml)
                .with_context(|| format!("{}: {stage}.{name}: unsupported value", path.display()))
                .and_then(|v| param_value(&v))?;
            cfg.set(stage, &name, &v)
                .with_context(|| format!("{}", path.display()))?;
        }
    }
    Ok(cfg)
}

/// A ROS parameter value as a pipeline one (the types the stages use).
pub fn param_value(v: &ppt_ros::ParameterValue) -> Result<ParamValue> {
    use ppt_ros::ParameterValue as R;
    Ok(match v {
        R::Boolean(b) => ParamValue::Bool(*b),
        R::Integer(i) => ParamValue::Int(*i),
        R::Double(d) => ParamValue::Double(*d),
        R::String(s) => ParamValue::String(s.clone()),
        R::StringArray(s) => ParamValue::Strings(s.clone()),
        other => bail!("unsupported parameter type {other:?}"),
    })
}

fn node_err(e: ppt_ros::RosError) -> anyhow::Error {
    anyhow::Error::new(e)
}

/// A stage's markers publisher and the markers' lifetime (s), when its parameters ask for them.
type Markers = Option<(
    ppt_ros::TypedPublisher<ppt_msgs::visualization_msgs::MarkerArray>,
    f64,
)>;

/// Opens the markers publisher `out` asks for (reliable, the node's depth), if any.
fn marker_publisher(
    node: &mut RosNode,
    out: Option<ppt_pipeline::config::MarkerOutput>,
) -> Result<Markers> {
    let Some(m) = out else {
        return Ok(None);
    };
    let q = ppt_ros::qos::reliable(node.depth());
    let publisher = node.publisher(&m.topic, &q).map_err(node_err)?;
    Ok(Some((publisher, m.lifetime_s)))
}

/// Durations of one kind of stage call (e.g. one tracker step), in 10 µs buckets up to 100 ms,
/// shown in the diagnostics line as `NAME_p50_us=.. NAME_p99_us=.. NAME_max_us=..`.
struct CallTimes {
    name: &'static str,
    buckets: Vec<u32>,
    count: u64,
    max_us: u64,
}

impl CallTimes {
    const BUCKET_US: u64 = 10;
    const BUCKETS: usize = 10_000;

    fn new(name: &'static str) -> Self {
        Self {
            name,
            buckets: vec![0; Self::BUCKETS],
            count: 0,
            max_us: 0,
        }
    }

    /// Times `f`, which returns one output per frame it completed, and records the duration
    /// shared out over those frames (a call that releases two buffered frames counts as two
    /// frames of half the time; one that only buffers records nothing).
    fn time_each<T>(&mut self, f: impl FnOnce() -> Vec<T>) -> Vec<T> {
        let start = std::time::Instant::now();
        let out = f();
        let total = u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
        if let Ok(n) = u64::try_from(out.len()) {
            for _ in 0..n {
                self.record(total / n.max(1));
            }
        }
        out
    }

    /// Times one call of `f`, which completes one frame.
    fn time<T>(&mut self, f: impl FnOnce() -> T) -> T {
        let start = std::time::Instant::now();
        let out = f();
        self.record(u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX));
        out
    }

    fn record(&mut self, us: u64) {
        let i = usize::try_from(us / Self::BUCKET_US)
            .unwrap_or(usize::MAX)
            .min(Self::BUCKETS - 1);
        self.buckets[i] += 1;
        self.count += 1;
        self.max_us = self.max_us.max(us);
    }

    /// Upper edge of the bucket holding quantile `q` (capped at the maximum seen).
    fn quantile_us(&self, q: f64) -> u64 {
        let rank = ((self.count as f64 * q).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, n) in self.buckets.iter().enumerate() {
            seen += u64::from(*n);
            if seen >= rank {
                return ((i as u64 + 1) * Self::BUCKET_US).min(self.max_us);
            }
        }
        self.max_us
    }
}

impl std::fmt::Display for CallTimes {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.count == 0 {
            return Ok(());
        }
        let n = self.name;
        write!(
            f,
            "{n}_p50_us={} {n}_p99_us={} {n}_max_us={}",
            self.quantile_us(0.5),
            self.quantile_us(0.99),
            self.max_us
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_params_file() -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/params.yaml")
    }

    /// The shipped params file is generated from the nodes' declarations (and so, for the
    /// pipeline stages, from `ppt_pipeline::config`): it must be exactly what they give.
    #[test]
    fn shipped_params_file_is_the_configuration() {
        let path = shipped_params_file();
        let want = params_yaml(LAUNCH_VALUES);
        let have = std::fs::read_to_string(&path).unwrap_or_default();
        if have != want && std::env::var_os("PPT_BLESS").is_some() {
            std::fs::write(&path, &want).unwrap();
            return;
        }
        assert!(
            have == want,
            "{} differs from the nodes' parameters: regenerate it with \
             `ppt node all --help-params > launch_scripts/params.yaml` \
             (or PPT_BLESS=1 cargo test -p ppt-nodes)",
            path.display()
        );
    }

    /// Read back as ROS does, the file gives every node every declared parameter at its default
    /// (or at the launch value), so the YAML rendering is what the parser reads.
    #[test]
    fn params_file_reads_back_as_the_defaults() {
        let dir = tempfile_dir();
        let path = dir.join("params.yaml");
        std::fs::write(&path, params_yaml(LAUNCH_VALUES)).unwrap();
        for name in NODES {
            let mut decls = ppt_ros::node::builtin_params();
            decls.extend(node_params(name).unwrap());
            let set = ppt_ros::ParamSet::resolve(&decls, &format!("/{name}"), &[&path], &[])
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            for d in &decls {
                let got = set.iter().find(|(n, _)| *n == d.name).unwrap().1;
                let launch = LAUNCH_VALUES
                    .iter()
                    .find(|(s, n, _, _)| (*s == name || *s == "/**") && *n == d.name);
                match launch {
                    Some((_, _, v, _)) => assert_eq!(&yaml_value(got), v, "{name}.{}", d.name),
                    None => assert_eq!(got, &d.default, "{name}.{}", d.name),
                }
            }
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    fn tempfile_dir() -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("ppt-nodes-params-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn stage_parameters_come_from_the_pipeline_configuration() {
        let decls = node_params("tracker").unwrap();
        let fields = ppt_pipeline::config::TrackerParams::default().fields();
        assert_eq!(decls.len(), fields.len());
        for (d, f) in decls.iter().zip(&fields) {
            assert_eq!((d.name, &d.description), (f.name, &f.doc));
        }
        // A value given to the node reaches the stage's parameters.
        let mut all = ppt_ros::node::builtin_params();
        all.extend(decls);
        let set = ppt_ros::ParamSet::resolve(
            &all,
            "/tracker",
            &[] as &[&str],
            &[("max_pending".into(), "3".into())],
        )
        .unwrap();
        let p: ppt_pipeline::config::TrackerParams = stage_params(&set).unwrap();
        assert_eq!(p.max_pending, 3);
    }

    #[test]
    fn call_time_quantiles() {
        let mut t = CallTimes::new("step");
        assert_eq!(t.to_string(), "");
        for _ in 0..3 {
            t.time_each(|| vec![()]);
        }
        t.time_each(|| {
            std::thread::sleep(Duration::from_millis(6));
            vec![(), ()]
        });
        assert!(t.time_each(Vec::<()>::new).is_empty());
        assert_eq!(
            t.count, 5,
            "two frames released by one call, none by a buffering one"
        );
        let line = t.to_string();
        assert!(line.starts_with("step_p50_us="), "{line}");
        assert!(t.quantile_us(0.5) < 1_000, "{line}");
        assert!(
            t.quantile_us(1.0) >= 3_000 && t.quantile_us(1.0) == t.max_us,
            "{line}"
        );
    }
}
