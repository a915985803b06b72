//! `ppt play BAG`: publishes a bag's topics on DDS with their original timing (scaled by
//! `--rate`), optionally `/clock` (rosgraph_msgs/Clock) for nodes with `use_sim_time`, with
//! the recorded QoS (transient local for latched topics such as `/tf_static`, reliable
//! keep-last otherwise). Payloads go out exactly as stored, undecoded.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_msgs::rosgraph_msgs::Clock;
use ppt_msgs::RosMessage;
use ppt_ros::raw::RawCdr;
use ppt_ros::{qos, RawPublisher, RosArgs, RosEnv, RosNode};
use ppt_rosbag::BagReader;

use ppt_pipeline::convert::time_msg;

/// Arguments of `ppt play`.
#[derive(Args)]
pub struct PlayArgs {
    /// Bag directory (or .mcap file).
    pub bag: PathBuf,
    /// Playback speed factor (2 = twice as fast).
    #[arg(long, default_value_t = 1.0)]
    pub rate: f64,
    /// Start again from the beginning when the bag ends (until SIGINT/SIGTERM). Each
    /// repetition is moved forward in time by the bag's length plus one frame period: log
    /// times, `/clock` and every `builtin_interfaces/Time` inside the messages (header and
    /// transform stamps), so consumers see time keep going.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Publish the log time on /clock before each message time step.
    #[arg(long)]
    pub clock: bool,
    /// Topics to play (comma-separated); default: all topics of known types.
    #[arg(long, value_delimiter = ',')]
    pub topics: Vec<String>,
    /// Before playing, wait until every played topic has at least this many subscribers.
    #[arg(long, default_value_t = 0)]
    pub wait_subscribers: usize,
    /// Give up waiting for subscribers after this many seconds.
    #[arg(long, default_value_t = 30.0)]
    pub wait_timeout: f64,
    /// Seconds to wait after the subscribers matched (lets the rest of the graph match too).
    #[arg(long, default_value_t = 0.0)]
    pub start_delay: f64,
    /// Seconds to stay up after the last message (after acknowledgments), so late
    /// retransmissions can still be answered before the writers go away.
    #[arg(long, default_value_t = 1.0)]
    pub linger: f64,
    /// ROS arguments (--ros-args ...), e.g. remaps of the played topics.
    #[arg(last = true, allow_hyphen_values = true)]
    pub ros_args: Vec<String>,
}

struct Played {
    name: String,
    info: ppt_msgs::TypeInfo,
    publisher: RawPublisher,
    /// Messages not played because their times could not be shifted (repetitions only).
    unshifted: u64,
}

/// What one pass over the bag played.
struct Pass {
    messages: u64,
    /// First and last log time (ns) of the pass, before any shift.
    span: Option<(u64, u64)>,
    /// Distinct log times of the pass.
    steps: u64,
}

impl Pass {
    /// How far the next repetition moves: the bag's length plus its mean step between log
    /// times (so the first frame of the repetition follows the last one by one frame period).
    fn length_ns(&self) -> i64 {
        let Some((first, last)) = self.span else {
            return 0;
        };
        let length = last.saturating_sub(first);
        let step = if self.steps > 1 {
            length / (self.steps - 1)
        } else {
            1_000_000
        };
        i64::try_from(length.saturating_add(step.max(1))).unwrap_or(i64::MAX)
    }
}

impl PlayArgs {
    /// Plays the bag.
    pub fn run(self) -> Result<()> {
        anyhow::ensure!(
            self.rate.is_finite() && self.rate > 0.0,
            "--rate must be a positive number"
        );
        let reader = BagReader::open(&self.bag)
            .with_context(|| format!("opening {}", self.bag.display()))?;
        let mut ros_args = vec!["--ros-args".to_string()];
        ros_args.extend(self.ros_args.iter().cloned());
        let args = RosArgs::parse(ros_args)?;
        let env = RosEnv::from_env()?;
        let mut node = RosNode::new("ppt_play", &[], &args, &env)?;
        // ros2-client's spinner runs on a one-worker runtime; the timed playback loop below
        // stays on this thread.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("ros-runtime")
            .enable_all()
            .build()
            .context("starting the tokio runtime")?;
        let spinner = node.spinner().map(|s| runtime.spawn(s));
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;

        let mut played = Vec::new();
        for t in reader.topics() {
            if !self.topics.is_empty() && !self.topics.contains(&t.name) {
                continue;
            }
            let Some(info) = ppt_msgs::registry::lookup(&t.ros_type) else {
                node.warn(&format!("skipping {}: unknown type {}", t.name, t.ros_type));
                continue;
            };
            let q = if qos::is_latched_yaml(&t.offered_qos_profiles) {
                qos::latched(node.depth())
            } else {
                qos::reliable(node.depth())
            };
            let publisher = node.raw_publisher(&t.name, info, &q)?;
            played.push(Played {
                name: t.name.clone(),
                info,
                publisher,
                unshifted: 0,
            });
        }
        for wanted in &self.topics {
            if !played.iter().any(|p| &p.name == wanted) {
                bail!("topic {wanted} is not in {}", self.bag.display());
            }
        }
        let clock = if self.clock {
            Some(node.raw_publisher("/clock", Clock::INFO, &qos::reliable(10))?)
        } else {
            None
        };
        self.wait_for_subscribers(&played, &stop)?;
        let topics: Vec<String> = played.iter().map(|p| p.name.clone()).collect();
        let names: Vec<&str> = topics.iter().map(String::as_str).collect();
        let mut total = 0u64;
        let mut shift_ns = 0i64;
        loop {
            let pass = self.play_once(
                &mut node,
                &reader,
                &mut played,
                &names,
                clock.as_ref(),
                &stop,
                shift_ns,
            )?;
            total += pass.messages;
            if !self.repeat || stop.load(Ordering::SeqCst) || pass.messages == 0 {
                break;
            }
            let length = pass.length_ns();
            shift_ns = shift_ns.saturating_add(length);
            // One frame period between the last frame of a pass and the first of the next.
            let step = length.saturating_sub(pass.span.map_or(0, |(a, b)| (b - a) as i64));
            std::thread::sleep(Duration::from_secs_f64(step as f64 * 1e-9 / self.rate));
        }
        for p in played.iter().filter(|p| p.unshifted > 0) {
            node.warn(&format!(
                "{}: {} message(s) of the repetitions not played: their times could not be \
                 shifted",
                p.name, p.unshifted
            ));
        }
        for p in played.iter().map(|p| &p.publisher).chain(clock.as_ref()) {
            if !p.wait_for_acks(Duration::from_secs(5)) {
                node.warn(&format!(
                    "{}: not every subscriber acknowledged the last messages",
                    p.topic()
                ));
            }
        }
        if self.linger > 0.0 && self.linger.is_finite() {
            std::thread::sleep(Duration::from_secs_f64(self.linger));
        }
        node.log_diagnostics("");
        node.info(&format!("played {total} messages"));
        drop((played, clock));
        runtime.block_on(node.close(spinner));
        Ok(())
    }

    fn wait_for_subscribers(&self, played: &[Played], stop: &AtomicBool) -> Result<()> {
        if self.wait_subscribers > 0 {
            let start = Instant::now();
            loop {
                let missing: Vec<&str> = played
                    .iter()
                    .filter(|p| p.publisher.matched() < self.wait_subscribers)
                    .map(|p| p.name.as_str())
                    .collect();
                if missing.is_empty() {
                    break;
                }
                if stop.load(Ordering::SeqCst) {
                    bail!("interrupted while waiting for subscribers");
                }
                if start.elapsed().as_secs_f64() > self.wait_timeout {
                    bail!(
                        "fewer than {} subscribers on {} after {} s",
                        self.wait_subscribers,
                        missing.join(", "),
                        self.wait_timeout
                    );
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        if self.start_delay > 0.0 && self.start_delay.is_finite() {
            std::thread::sleep(Duration::from_secs_f64(self.start_delay));
        }
        Ok(())
    }

    /// Plays the bag once, every time moved by `shift_ns` (log times, `/clock`, the times
    /// inside the messages).
    #[allow(clippy::too_many_arguments)]
    fn play_once(
        &self,
        node: &mut RosNode,
        reader: &BagReader,
        played: &mut [Played],
        names: &[&str],
        clock: Option<&RawPublisher>,
        stop: &AtomicBool,
        shift_ns: i64,
    ) -> Result<Pass> {
        let start = Instant::now();
        let mut first: Option<u64> = None;
        let mut last_clock: Option<u64> = None;
        let mut pass = Pass {
            messages: 0,
            span: None,
            steps: 0,
        };
        for raw in reader.messages(names) {
            let mut raw = raw.with_context(|| format!("reading {}", self.bag.display()))?;
            if stop.load(Ordering::SeqCst) {
                break;
            }
            let t0 = *first.get_or_insert(raw.log_time_ns);
            let span = pass.span.get_or_insert((t0, t0));
            if raw.log_time_ns != span.1 || pass.steps == 0 {
                pass.steps += 1;
            }
            span.1 = span.1.max(raw.log_time_ns);
            let log_time = raw.log_time_ns.saturating_add_signed(shift_ns);
            let offset = Duration::from_secs_f64(
                raw.log_time_ns.saturating_sub(t0) as f64 * 1e-9 / self.rate,
            );
            if let Some(wait) = offset.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
            if let Some(c) = clock {
                if last_clock != Some(log_time) {
                    last_clock = Some(log_time);
                    let stamp = i64::try_from(log_time).unwrap_or(i64::MAX);
                    let msg = Clock {
                        clock: time_msg(stamp),
                    };
                    let bytes = ppt_msgs::cdr::to_bytes(&msg)?;
                    node.publish_raw(c, RawCdr(bytes))?;
                }
            }
            let Some(p) = played.iter_mut().find(|p| *p.name == *raw.topic) else {
                continue;
            };
            if shift_ns != 0 {
                if let Err(e) = ppt_msgs::retime::shift_times(&p.info, &mut raw.data, shift_ns) {
                    if p.unshifted == 0 {
                        node.warn(&format!("{}: not shifting its times: {e}", p.name));
                    }
                    p.unshifted += 1;
                    continue;
                }
            }
            node.publish_raw(&p.publisher, RawCdr(raw.data))?;
            pass.messages += 1;
            node.tick("");
        }
        Ok(pass)
    }
}
