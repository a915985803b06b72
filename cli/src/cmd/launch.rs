//! `ppt launch`: the four pipeline nodes as separate processes, from the one launch description
//! (`ppt_nodes::launch`), optionally fed by `ppt play BAG --clock` and recorded by `ppt node
//! echo`. SIGINT/SIGTERM stop every node upstream first (each finishes its outputs: the
//! recorder commits its open shard) and exit 130/143.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_nodes::launch::{stop_in_order, stop_order, LaunchSpec, Process};
use ppt_pipeline::names;

/// Arguments of `ppt launch`.
#[derive(Args)]
pub struct LaunchArgs {
    /// Params file of every node (default: launch_scripts/params.yaml of the workspace the
    /// binary was built in, when it exists).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Play this bag (`ppt play --clock`) into the pipeline, then stop once it went through.
    #[arg(long)]
    bag: Option<PathBuf>,
    /// Playback rate of --bag.
    #[arg(long, default_value_t = 1.0)]
    rate: f64,
    /// The recorder's dataset folder (default: the params file's `output`).
    #[arg(long)]
    dataset: Option<PathBuf>,
    /// Forecaster: `default` (the shipped model), `cv` or a model folder (default: the params
    /// file's, else `default`).
    #[arg(long, value_name = "default|cv|DIR")]
    model: Option<String>,
    /// Also record /tracks, /predictions, the model version of each frame (/predictions/model)
    /// and the markers into this bag (`ppt node echo`).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Close the loop online: a model registry (started from `--model`, else the shipped model,
    /// when it does not exist) that the forecaster follows, and `ppt node trainer` finetuning
    /// it on the recorder's `--dataset` as parts are committed (docs/online.md). Trainer
    /// parameters with `--param trainer.NAME:=VALUE`.
    #[arg(long, requires = "dataset", value_name = "DIR")]
    models: Option<PathBuf>,
    /// Extra parameter of one node, `NODE.NAME:=VALUE` (repeatable), e.g.
    /// `forecaster.threads:=1`, `trainer.epochs:=5`.
    #[arg(long = "param", value_name = "NODE.NAME:=VALUE")]
    node_params: Vec<String>,
}

/// How the launch ended.
enum End {
    /// The bag went through the pipeline (or a node stopped by itself).
    Done,
    /// A signal asked for the stop; the process exits with this code.
    Signal(i32),
}

impl LaunchArgs {
    /// Starts the nodes, waits, stops them.
    pub fn run(self) -> Result<()> {
        anyhow::ensure!(
            self.rate.is_finite() && self.rate > 0.0,
            "--rate must be a positive number"
        );
        let shipped =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../launch_scripts/params.yaml");
        let params_file = match self.params.clone() {
            Some(p) => Some(p),
            None => shipped.is_file().then_some(shipped),
        };
        if let Some(p) = &params_file {
            anyhow::ensure!(p.is_file(), "no params file {}", p.display());
        }
        if let Some(bag) = &self.bag {
            ppt_rosbag::BagReader::open(bag)
                .with_context(|| format!("opening bag {}", bag.display()))?;
        }
        let spec = LaunchSpec {
            ppt: std::env::current_exe().context("locating the ppt binary")?,
            params_file,
            // A played bag carries its own time (`ppt play --clock`), whatever the file says.
            params: if self.bag.is_some() {
                vec!["use_sim_time:=true".into()]
            } else {
                Vec::new()
            },
            ..LaunchSpec::default()
        };
        let mut per_node: Vec<(&str, String)> = Vec::new();
        if let Some(d) = &self.dataset {
            per_node.push(("recorder", format!("output:={}", d.display())));
        }
        let mut trainer_params: Vec<String> = Vec::new();
        if let Some(models) = &self.models {
            if !ppt_forecast::registry::Registry::is_registry(models) {
                let first = self.model.as_deref().unwrap_or(ppt_forecast::SHIPPED);
                ppt_pipeline::trainer::init_registry(models, first)
                    .with_context(|| format!("starting the model registry {}", models.display()))?;
            }
            per_node.push(("forecaster", format!("model:={}", models.display())));
            if let Some(d) = &self.dataset {
                trainer_params.push(format!("dataset:={}", d.display()));
            }
            trainer_params.push(format!("models:={}", models.display()));
        } else if let Some(m) = &self.model {
            per_node.push(("forecaster", format!("model:={m}")));
        }
        for p in &self.node_params {
            let (node, param) = p
                .split_once('.')
                .filter(|(n, _)| {
                    ppt_nodes::launch::PIPELINE.contains(n)
                        || (*n == "trainer" && self.models.is_some())
                })
                .with_context(|| {
                    format!(
                        "--param {p:?}: expected NODE.NAME:=VALUE with NODE one of the pipeline's \
                         (or trainer, with --models)"
                    )
                })?;
            if node == "trainer" {
                trainer_params.push(param.to_string());
            } else {
                per_node.push((node, param.to_string()));
            }
        }

        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("starting the tokio runtime")?;
        let (end, errors) = runtime.block_on(async {
            use tokio::signal::unix::{signal, SignalKind};
            let mut interrupt = signal(SignalKind::interrupt()).context("handling SIGINT")?;
            let mut terminate = signal(SignalKind::terminate()).context("handling SIGTERM")?;
            // Downstream first: the recorder of the outputs, then the pipeline.
            let mut echo = self
                .record
                .as_ref()
                .map(|r| {
                    let mut p = vec![
                        format!("output:={}", r.display()),
                        format!(
                            "topics:=[/tracks, /predictions, {}, {}, {}]",
                            names::MODEL_VERSION_TOPIC,
                            names::TRACK_MARKERS_TOPIC,
                            names::PREDICTION_MARKERS_TOPIC
                        ),
                        "types:=[autoware_perception_msgs/msg/TrackedObjects, \
                         autoware_perception_msgs/msg/PredictedObjects, ppt_msgs/msg/ModelVersion, \
                         visualization_msgs/msg/MarkerArray, visualization_msgs/msg/MarkerArray]"
                            .into(),
                    ];
                    if self.bag.is_some() {
                        p.push("idle_timeout_s:=3.0".into());
                    }
                    spec.start_node("echo", &p)
                })
                .transpose()?;
            let mut nodes = spec.start_pipeline(&per_node)?;
            if self.models.is_some() {
                nodes.push(spec.start_node("trainer", &trainer_params)?);
            }
            let mut play = match &self.bag {
                Some(bag) => Some(spec.start(
                    "play",
                    &[
                        "play".into(),
                        bag.display().to_string(),
                        "--clock".into(),
                        "--rate".into(),
                        self.rate.to_string(),
                        "--topics".into(),
                        "/tf,/detections".into(),
                        "--wait-subscribers".into(),
                        "1".into(),
                        "--start-delay".into(),
                        "2".into(),
                    ],
                )?),
                None => None,
            };
            let mut tick = tokio::time::interval(Duration::from_millis(100));
            let mut drain_until: Option<Instant> = None;
            let end = loop {
                tokio::select! {
                    _ = interrupt.recv() => break End::Signal(130),
                    _ = terminate.recv() => break End::Signal(143),
                    _ = tick.tick() => {}
                }
                if let Some(dead) = first_exited(&mut nodes)? {
                    tracing::error!("node {dead} exited; stopping the others");
                    break End::Done;
                }
                if let Some(p) = play.as_mut() {
                    if let Some(status) = p.child.try_wait()? {
                        if !status.success() {
                            bail!("ppt play failed: {status}");
                        }
                        // Let the last frames through: the echo node stops by itself once
                        // idle; without it, two seconds.
                        let until = drain_until
                            .get_or_insert_with(|| Instant::now() + Duration::from_secs(2));
                        let echo_done = match echo.as_mut() {
                            Some(e) => e.child.try_wait()?.is_some(),
                            None => Instant::now() >= *until,
                        };
                        if echo_done {
                            break End::Done;
                        }
                    }
                }
            };
            play.take();
            stop_order(&mut nodes);
            nodes.extend(echo.take());
            let errors = stop_in_order(&mut nodes, Duration::from_secs(15));
            Ok::<_, anyhow::Error>((end, errors))
        })?;
        for e in &errors {
            tracing::error!("{e}");
        }
        match end {
            End::Signal(code) => std::process::exit(code),
            End::Done if errors.is_empty() => Ok(()),
            End::Done => bail!("{} node(s) did not stop cleanly", errors.len()),
        }
    }
}

/// The name of the first node that has exited, if any.
fn first_exited(nodes: &mut [Process]) -> Result<Option<String>> {
    for p in nodes.iter_mut() {
        if p.child.try_wait()?.is_some() {
            return Ok(Some(p.name.clone()));
        }
    }
    Ok(None)
}
