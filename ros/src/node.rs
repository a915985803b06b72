//! [`RosNode`]: one ROS 2 node per process (several ros2-client nodes in one process break
//! match counting), with `/rosout`, parameter services, raw-CDR topics and diagnostics.
//!
//! The node runs on tokio: [`RosNode::next`] awaits the subscriptions (their readiness, on
//! tokio's reactor) and returns whatever arrived on any of them, so a stage loop is `select!`
//! over `node.next()`, a timer and the signals, with no async code in the stages.
//! ros2-client's spinner (parameter services, discovery bookkeeping) is a task on the same
//! runtime ([`RosNode::spinner`]), and [`RosNode::close`] stops the node in an order that
//! leaves RustDDS nothing to tear down after its event loop is gone.

use std::cell::Cell;
use std::future::Future;
use std::marker::PhantomData;
use std::time::{Duration, Instant};

use ppt_msgs::rosgraph_msgs::Clock;
use ppt_msgs::{cdr, RosMessage, TypeInfo};
use ros2_client::log::LogLevel;
use ros2_client::rosout::{NodeLoggingHandle, RosoutRaw};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, QosProfile};
use rustdds::no_key::{DataWriter, SimpleDataReader};
use rustdds::{DataWriterStatus, QosPolicyBuilder, StatusEvented};

use crate::args::RosArgs;
use crate::diagnostics::Diagnostics;
use crate::env::RosEnv;
use crate::names::Names;
use crate::params::{ParamDecl, ParamSet, ParameterValue};
use crate::qos;
use crate::raw::{RawAdapter, RawCdr};
use crate::RosError;

/// Longest wait of [`RosNode::next`] between looks at the readers.
pub const MAX_SLEEP: Duration = Duration::from_millis(5);

/// The raw descriptor of the readers' epoll set, for tokio's reactor (the `mio::Poll` owns it).
struct PollFd(std::os::fd::RawFd);

impl std::os::fd::AsRawFd for PollFd {
    fn as_raw_fd(&self) -> std::os::fd::RawFd {
        self.0
    }
}

/// Parameters every node has, besides its own.
pub fn builtin_params() -> Vec<ParamDecl> {
    vec![
        ParamDecl::new(
            "use_sim_time",
            ParameterValue::Boolean(false),
            "take the time from /clock (rosgraph_msgs/Clock) instead of the system clock",
        ),
        ParamDecl::new(
            "qos_depth",
            ParameterValue::Integer(1000),
            "keep-last history depth of every reliable topic",
        ),
        ParamDecl::new(
            "diagnostics_period_s",
            ParameterValue::Double(5.0),
            "seconds between diagnostics lines (0: never)",
        ),
    ]
}

/// Handle of one subscription of a [`RosNode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SubId(pub usize);

/// One received payload.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Incoming {
    /// The subscription it came on.
    pub sub: SubId,
    /// The payload, header included.
    pub payload: RawCdr,
}

/// A publisher of raw payloads on one topic.
pub struct RawPublisher {
    topic: String,
    writer: DataWriter<RawCdr, RawAdapter>,
    matched: Cell<i32>,
    /// Bytes of the last message [`RosNode::publish`] encoded: the next one's buffer size.
    last_len: Cell<usize>,
}

impl RawPublisher {
    /// The resolved topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Waits until every matched reliable subscription acknowledged everything written, at
    /// most `max_wait`; `false` on timeout. A publisher that exits right after its last write
    /// would otherwise lose samples a subscriber had not yet received.
    pub fn wait_for_acks(&self, max_wait: Duration) -> bool {
        self.writer
            .wait_for_acknowledgments(max_wait)
            .unwrap_or(false)
    }

    /// Number of subscriptions currently matched, from the writer's status events.
    pub fn matched(&self) -> usize {
        while let Some(status) = self.writer.try_recv_status() {
            if let DataWriterStatus::PublicationMatched { current, .. } = status {
                self.matched.set(current.count());
            }
        }
        usize::try_from(self.matched.get()).unwrap_or(0)
    }
}

/// A publisher of one message type.
pub struct TypedPublisher<M> {
    raw: RawPublisher,
    _type: PhantomData<fn(M)>,
}

impl<M> TypedPublisher<M> {
    /// The untyped publisher underneath.
    pub fn raw(&self) -> &RawPublisher {
        &self.raw
    }
}

struct Sub {
    topic: String,
    reader: SimpleDataReader<RawCdr, RawAdapter>,
}

/// A ROS 2 node.
pub struct RosNode {
    names: Names,
    params: ParamSet,
    node: Node,
    dds_pub: rustdds::Publisher,
    dds_sub: rustdds::Subscriber,
    subs: Vec<Sub>,
    /// The readiness poll awaited on tokio (declared before `readiness`, so it is dropped
    /// first); made on the first [`RosNode::next`], inside the runtime.
    ready: Option<tokio::io::unix::AsyncFd<PollFd>>,
    /// Readiness of the readers (token = subscription index), registered once per
    /// subscription, so waiting costs nothing per message.
    readiness: mio::Poll,
    events: mio::Events,
    clock: Option<SubId>,
    sim_now: Option<i64>,
    logger: NodeLoggingHandle,
    diagnostics: Diagnostics,
    diagnostics_period: Option<Duration>,
    last_diagnostics: Instant,
    depth: usize,
    spinner: Option<ros2_client::Spinner>,
    /// Kept until [`RosNode::close`] has let the spinner finish.
    participant: rustdds::DomainParticipant,
}

fn message_type_name(info: &TypeInfo) -> Result<MessageTypeName, RosError> {
    let mut parts = info.ros_type.split('/');
    match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(pkg), Some("msg"), Some(ty), None) => Ok(MessageTypeName::new(pkg, ty)),
        _ => Err(RosError::Name {
            name: info.ros_type.to_string(),
            reason: "not a pkg/msg/Type message type".into(),
        }),
    }
}

impl RosNode {
    /// Creates the node `default_name` (overridable with `-r __node:=`) with the parameters
    /// `decls` plus [`builtin_params`], resolved from `args`, on the participant `env` gives.
    pub fn new(
        default_name: &str,
        decls: &[ParamDecl],
        args: &RosArgs,
        env: &RosEnv,
    ) -> Result<Self, RosError> {
        let names = Names::new(
            args.namespace.as_deref().unwrap_or("/"),
            args.node_name.as_deref().unwrap_or(default_name),
            args.remaps.clone(),
        )?;
        let mut all = builtin_params();
        all.extend(decls.iter().cloned());
        let params = ParamSet::resolve(
            &all,
            &names.fully_qualified(),
            &args.params_files,
            &args.params,
        )?;
        let participant = env.participant()?;
        let ctx = Context::from_domain_participant(participant.clone())
            .map_err(|e| RosError::dds("ROS context", e))?;
        let mut options = NodeOptions::new()
            .enable_rosout(!args.disable_rosout)
            .start_parameter_services(true);
        for (name, value) in params.iter() {
            options = options.declare_parameter(name, value.clone());
        }
        let node_name =
            NodeName::new(names.namespace(), names.node()).map_err(|e| RosError::Name {
                name: names.fully_qualified(),
                reason: format!("{e:?}"),
            })?;
        let mut node = ctx
            .new_node(node_name, options)
            .map_err(|e| RosError::dds("node", format!("{e:?}")))?;
        let spinner = node
            .spinner()
            .map_err(|e| RosError::dds("node spinner", e))?;
        let policies = QosPolicyBuilder::new().build();
        let dds_pub = participant
            .create_publisher(&policies)
            .map_err(|e| RosError::dds("DDS publisher", e))?;
        let dds_sub = participant
            .create_subscriber(&policies)
            .map_err(|e| RosError::dds("DDS subscriber", e))?;
        let period = params.double("diagnostics_period_s")?;
        let depth = params.count("qos_depth")?;
        let logger = node.logging_handle();
        let mut this = Self {
            names,
            params,
            node,
            dds_pub,
            dds_sub,
            subs: Vec::new(),
            ready: None,
            readiness: mio::Poll::new().map_err(|e| RosError::dds("readiness poll", e))?,
            events: mio::Events::with_capacity(64),
            clock: None,
            sim_now: None,
            logger,
            diagnostics: Diagnostics::default(),
            diagnostics_period: (period > 0.0 && period.is_finite())
                .then(|| Duration::from_secs_f64(period)),
            last_diagnostics: Instant::now(),
            depth,
            spinner: Some(spinner),
            participant,
        };
        if this.params.bool("use_sim_time")? {
            let id = this.subscribe("/clock", Clock::INFO, &qos::reliable(10))?;
            this.clock = Some(id);
        }
        Ok(this)
    }

    /// The resolved parameters.
    pub fn params(&self) -> &ParamSet {
        &self.params
    }

    /// Name resolution of this node (namespace, remaps).
    pub fn names(&self) -> &Names {
        &self.names
    }

    /// The `qos_depth` parameter.
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// The counters, for stages that add their own drop reasons.
    pub fn diagnostics_mut(&mut self) -> &mut Diagnostics {
        &mut self.diagnostics
    }

    /// The counters.
    pub fn diagnostics(&self) -> &Diagnostics {
        &self.diagnostics
    }

    fn topic(
        &self,
        name: &str,
        info: &TypeInfo,
        qos: &QosProfile,
    ) -> Result<(String, rustdds::Topic), RosError> {
        let resolved = self.names.resolve(name)?;
        let ros_name = Name::parse(&resolved).map_err(|e| RosError::Name {
            name: resolved.clone(),
            reason: format!("{e:?}"),
        })?;
        let topic = self
            .node
            .create_topic(&ros_name, message_type_name(info)?, qos)
            .map_err(|e| RosError::dds(format!("topic {resolved}"), e))?;
        Ok((resolved, topic))
    }

    /// Subscribes to `name` (resolved through namespace and remaps) carrying `info`'s type.
    pub fn subscribe(
        &mut self,
        name: &str,
        info: TypeInfo,
        qos: &QosProfile,
    ) -> Result<SubId, RosError> {
        let (resolved, topic) = self.topic(name, &info, qos)?;
        let reader = self
            .dds_sub
            .create_simple_datareader_no_key::<RawCdr, RawAdapter>(
                &topic,
                Some(qos::dds_policies(qos)),
            )
            .map_err(|e| RosError::dds(format!("reader on {resolved}"), e))?;
        let mut reader = reader;
        let id = self.subs.len();
        self.readiness
            .registry()
            .register(&mut reader, mio::Token(id), mio::Interest::READABLE)
            .map_err(|e| RosError::dds(format!("readiness of the reader on {resolved}"), e))?;
        self.subs.push(Sub {
            topic: resolved,
            reader,
        });
        Ok(SubId(id))
    }

    /// The resolved topic of a subscription.
    pub fn sub_topic(&self, id: SubId) -> &str {
        self.subs.get(id.0).map_or("", |s| s.topic.as_str())
    }

    /// A publisher of raw payloads of type `info` on `name`.
    pub fn raw_publisher(
        &mut self,
        name: &str,
        info: TypeInfo,
        qos: &QosProfile,
    ) -> Result<RawPublisher, RosError> {
        let (resolved, topic) = self.topic(name, &info, qos)?;
        let writer = self
            .dds_pub
            .create_datawriter_no_key::<RawCdr, RawAdapter>(&topic, Some(qos::dds_policies(qos)))
            .map_err(|e| RosError::dds(format!("writer on {resolved}"), e))?;
        Ok(RawPublisher {
            topic: resolved,
            writer,
            matched: Cell::new(0),
            last_len: Cell::new(0),
        })
    }

    /// A publisher of `M` on `name`.
    pub fn publisher<M: RosMessage>(
        &mut self,
        name: &str,
        qos: &QosProfile,
    ) -> Result<TypedPublisher<M>, RosError> {
        Ok(TypedPublisher {
            raw: self.raw_publisher(name, M::INFO, qos)?,
            _type: PhantomData,
        })
    }

    /// Publishes a raw payload.
    pub fn publish_raw(&mut self, p: &RawPublisher, payload: RawCdr) -> Result<(), RosError> {
        p.writer
            .write(payload, None)
            .map_err(|e| RosError::dds(format!("publishing on {}", p.topic), format!("{e:?}")))?;
        self.diagnostics.published(&p.topic);
        Ok(())
    }

    /// Publishes a message.
    pub fn publish<M: RosMessage>(
        &mut self,
        p: &TypedPublisher<M>,
        msg: &M,
    ) -> Result<(), RosError> {
        // A little more than last time, since message sizes follow the number of objects.
        let capacity = p.raw.last_len.get() + p.raw.last_len.get() / 8;
        let bytes =
            cdr::to_bytes_with_capacity(msg, capacity).map_err(|source| RosError::Encode {
                topic: p.raw.topic.clone(),
                source,
            })?;
        p.raw.last_len.set(bytes.len());
        self.publish_raw(&p.raw, RawCdr(bytes))
    }

    /// Everything that arrived since the last call, in per-subscription arrival order.
    /// `/clock` (with `use_sim_time`) is consumed here and never returned.
    pub fn poll(&mut self) -> Vec<Incoming> {
        let mut out = Vec::new();
        for (i, sub) in self.subs.iter().enumerate() {
            loop {
                match sub.reader.try_take_one() {
                    Ok(Some(change)) => {
                        self.diagnostics.received(&sub.topic);
                        out.push(Incoming {
                            sub: SubId(i),
                            payload: change.into_value(),
                        });
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!(topic = %sub.topic, "read error: {e:?}");
                        self.diagnostics.dropped("read_error", 1);
                        break;
                    }
                }
            }
        }
        if let Some(clock) = self.clock {
            let mut rest = Vec::with_capacity(out.len());
            for m in out {
                if m.sub != clock {
                    rest.push(m);
                } else if let Some(c) = self.decode::<Clock>(&m) {
                    self.sim_now =
                        Some(i64::from(c.clock.sec) * 1_000_000_000 + i64::from(c.clock.nanosec));
                }
            }
            out = rest;
        }
        out
    }

    /// ros2-client's spinner (parameter services, discovery bookkeeping) as a future to spawn
    /// on the runtime once; `None` after the first call.
    pub fn spinner(&mut self) -> Option<impl Future<Output = ()> + Send + 'static> {
        let spinner = self.spinner.take()?;
        Some(async move {
            if let Err(e) = spinner.spin().await {
                tracing::error!("ROS spinner stopped: {e:?}");
            }
        })
    }

    /// Stops the node: drops its readers and writers, lets the spinner task (`spinner`, from
    /// [`RosNode::spinner`]) finish, and only then releases the DDS participant, so that no
    /// entity is torn down after the participant's event loop is gone (RustDDS logs an error
    /// for each one that is).
    pub async fn close(self, spinner: Option<tokio::task::JoinHandle<()>>) {
        let participant = self.participant.clone();
        drop(self);
        if let Some(task) = spinner {
            if tokio::time::timeout(Duration::from_secs(2), task)
                .await
                .is_err()
            {
                tracing::debug!("the ROS spinner did not stop within 2 s");
            }
        }
        drop(participant);
    }

    /// Waits until something arrives on a subscription and returns everything that has, in
    /// per-subscription arrival order (as [`RosNode::poll`]). The readers' readiness (one
    /// epoll set, registered once) is awaited on tokio's reactor, and looked at again every
    /// [`MAX_SLEEP`] so that a lost wake-up costs a few milliseconds at most. Cancel-safe:
    /// messages are taken only when the call returns, so a caller can race it against a timer
    /// and signals. Without subscriptions it never returns.
    pub async fn next(&mut self) -> Vec<Incoming> {
        if self.subs.is_empty() {
            return std::future::pending().await;
        }
        loop {
            let got = self.poll();
            if !got.is_empty() {
                return got;
            }
            if self.ready.is_none() {
                let fd = PollFd(std::os::fd::AsRawFd::as_raw_fd(&self.readiness));
                // SAFETY: the descriptor is the epoll set of `self.readiness`, which lives in
                // this node and is dropped after `self.ready` (field order), so it stays open and
                // the same for the whole life of the AsyncFd.
                let registered = unsafe {
                    tokio::io::unix::AsyncFd::register_with_interest(
                        fd,
                        tokio::io::Interest::READABLE,
                    )
                };
                match registered {
                    Ok(ready) => self.ready = Some(ready),
                    Err(e) => {
                        tracing::warn!("awaiting the readers: {e}; looking every few ms instead");
                        tokio::time::sleep(MAX_SLEEP).await;
                        continue;
                    }
                }
            }
            let Some(ready) = self.ready.as_ref() else {
                continue;
            };
            if let Ok(Ok(mut guard)) = tokio::time::timeout(MAX_SLEEP, ready.readable()).await {
                // Drain the readiness events so the epoll set reads as idle again.
                if let Err(e) = self.readiness.poll(&mut self.events, Some(Duration::ZERO)) {
                    if e.kind() != std::io::ErrorKind::Interrupted {
                        tracing::debug!("draining reader readiness: {e}");
                    }
                }
                guard.clear_ready();
            }
        }
    }

    /// Decodes a payload as `M`; a malformed one is counted as `malformed_cdr`, logged and
    /// dropped.
    pub fn decode<M: RosMessage>(&mut self, m: &Incoming) -> Option<M> {
        match cdr::from_bytes::<M>(&m.payload.0) {
            Ok(v) => Some(v),
            Err(e) => {
                self.diagnostics.dropped("malformed_cdr", 1);
                let topic = self.sub_topic(m.sub).to_string();
                tracing::debug!(%topic, "dropping malformed payload: {e}");
                None
            }
        }
    }

    /// Nanoseconds since the epoch: `/clock` with `use_sim_time` (`None` before the first
    /// clock message), else the system clock.
    pub fn now_ns(&self) -> Option<i64> {
        if self.clock.is_some() {
            return self.sim_now;
        }
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        i64::try_from(now.as_nanos()).ok()
    }

    fn log(&self, level: LogLevel, msg: &str) {
        match level {
            LogLevel::Fatal | LogLevel::Error => {
                tracing::error!(node = %self.names.node(), "{msg}")
            }
            LogLevel::Warn => tracing::warn!(node = %self.names.node(), "{msg}"),
            LogLevel::Info => tracing::info!(node = %self.names.node(), "{msg}"),
            LogLevel::Debug => tracing::debug!(node = %self.names.node(), "{msg}"),
        }
        let stamp = ros2_client::builtin_interfaces::Time::from_nanos(self.now_ns().unwrap_or(0));
        // Publishing the log line is best effort; rosout_raw also emits a tracing event.
        if let Some(w) = self.logger.rosout_writer().as_ref() {
            let _ = w.publish(ros2_client::Log {
                stamp,
                level: level as u8,
                name: self.names.fully_qualified(),
                msg: msg.to_string(),
                file: file!().to_string(),
                function: String::new(),
                line: line!(),
            });
        }
    }

    /// Logs at info level to stderr and `/rosout`.
    pub fn info(&self, msg: &str) {
        self.log(LogLevel::Info, msg);
    }

    /// Logs at warn level to stderr and `/rosout`.
    pub fn warn(&self, msg: &str) {
        self.log(LogLevel::Warn, msg);
    }

    /// Logs the diagnostics line (with `extra` appended) when the period has passed.
    pub fn tick(&mut self, extra: &str) {
        let Some(period) = self.diagnostics_period else {
            return;
        };
        if self.last_diagnostics.elapsed() >= period {
            self.last_diagnostics = Instant::now();
            self.log_diagnostics(extra);
        }
    }

    /// Logs the diagnostics line now.
    pub fn log_diagnostics(&self, extra: &str) {
        let line = self.diagnostics.line();
        if extra.is_empty() {
            self.info(&line);
        } else {
            self.info(&format!("{line}; {extra}"));
        }
    }
}
