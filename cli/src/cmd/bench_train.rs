//! `ppt bench train`: training samples/s of candle against a PyTorch twin of the same model
//! (`bench/torch_twin/twin.py`), on the same batches from the same initial weights, back to back.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::Context;
use clap::Args;
use ppt_dataset::read_datasets;
use ppt_forecast::bench::{
    candle_threads, synthetic_training_scenes, time_training, training_batches, write_twin_inputs,
    StepPhases,
};
use ppt_forecast::{build_scenes, Device, ForecastModel, ModelSize, SampleConfig, TrainConfig};
use rand::seq::SliceRandom;
use rand::SeedableRng;

/// The twin, built into the binary so that the bench runs from any folder; `--twin` runs
/// another copy.
const TWIN_SOURCE: &str = include_str!("../../../bench/torch_twin/twin.py");

/// How to get a torch that the twin can import.
const INSTALL_HINT: &str = "install the CPU wheel with `pip install torch --index-url \
     https://download.pytorch.org/whl/cpu` (or name a Python that has torch with --python or \
     PPT_TORCH_PYTHON)";

/// Arguments of `ppt bench train`.
#[derive(Args)]
pub struct BenchTrainArgs {
    /// Model sizes to time (small, base, large).
    #[arg(long, value_delimiter = ',', default_value = "small,base")]
    size: Vec<ModelSize>,
    /// Timed training steps per run.
    #[arg(long, default_value_t = 20)]
    steps: usize,
    /// Untimed steps before them.
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    /// Scenes per step.
    #[arg(long, default_value_t = 16)]
    batch_scenes: usize,
    /// Agents per synthetic scene (ignored with --data).
    #[arg(long, default_value_t = 8)]
    agents: usize,
    /// Distinct batches, cycled through by both.
    #[arg(long, default_value_t = 4)]
    batches: usize,
    /// Threads of both: candle's matrix products (RAYON_NUM_THREADS) and element-wise ops
    /// (CANDLE_NUM_THREADS), torch's intra-op pool (torch.set_num_threads) [default: candle's
    /// current setting, one thread unless RAYON_NUM_THREADS says otherwise].
    #[arg(long)]
    threads: Option<usize>,
    /// Times each run (candle then torch) this often, for the noise.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Dataset folders to cut the batches from instead of synthetic scenes.
    #[arg(long, num_args = 1..)]
    data: Vec<PathBuf>,
    /// The Python that runs the twin.
    #[arg(long, env = "PPT_TORCH_PYTHON", default_value = "python3")]
    python: PathBuf,
    /// Run this twin script instead of the copy built into `ppt`.
    #[arg(long)]
    twin: Option<PathBuf>,
    /// Keep the exported weights, batches and reference outputs in this folder (one subfolder
    /// per size) instead of a temporary one.
    #[arg(long)]
    keep: Option<PathBuf>,
    /// Seed of the initial weights and the batch order.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// What the twin reported for one timed run.
struct TorchRun {
    samples_per_s: f64,
    steps: usize,
    phases: StepPhases,
}

/// The twin script on one size's exported inputs.
struct Twin<'a> {
    python: &'a Path,
    script: &'a Path,
    dir: &'a Path,
}

impl Twin<'_> {
    /// Runs the twin's reference check: the table cell and a line on the errors.
    fn check(&self) -> anyhow::Result<(String, String)> {
        let v = match twin_json(
            self.python,
            self.script,
            &["check".into(), self.dir.display().to_string()],
        )? {
            Ok(v) => v,
            Err(e) => return Ok(("error".into(), format!("twin check failed: {e}"))),
        };
        let ok = v.get("ok").and_then(serde_json::Value::as_bool) == Some(true);
        let errs = v.get("errors").cloned().unwrap_or_default();
        let worst = |k: &str| errs.get(k).and_then(serde_json::Value::as_f64);
        let fwd = ["traj", "logits", "loss"]
            .iter()
            .filter_map(|k| worst(k))
            .fold(0f64, f64::max);
        let note = format!(
            "twin check {}: largest relative error of traj, logits and loss {fwd:.1e}, of the \
             gradients {:.1e} ({}), of the loss after one AdamW step {:.1e}",
            if ok { "passed" } else { "FAILED" },
            worst("grads").unwrap_or(f64::NAN),
            v.get("worst_grad")
                .and_then(serde_json::Value::as_str)
                .unwrap_or("-"),
            worst("loss_after_step").unwrap_or(f64::NAN)
        );
        let cell = format!("{} ({fwd:.0e})", if ok { "yes" } else { "NO" });
        Ok((cell, note))
    }

    /// Times the twin's training steps.
    fn bench(
        &self,
        steps: usize,
        warmup: usize,
        threads: usize,
    ) -> anyhow::Result<Result<TorchRun, String>> {
        let args = [
            "bench".to_string(),
            self.dir.display().to_string(),
            "--steps".into(),
            steps.to_string(),
            "--warmup".into(),
            warmup.to_string(),
            "--threads".into(),
            threads.to_string(),
        ];
        Ok(
            twin_json(self.python, self.script, &args)?.map(|v| TorchRun {
                samples_per_s: v
                    .get("samples_per_s")
                    .and_then(serde_json::Value::as_f64)
                    .unwrap_or(f64::NAN),
                steps: v
                    .get("steps")
                    .and_then(serde_json::Value::as_u64)
                    .map_or(steps, |s| s as usize),
                phases: phases_from(v.get("phases").unwrap_or(&serde_json::Value::Null)),
            }),
        )
    }
}

/// The last line of the twin's output as JSON; its `error`, when it has one, as the error.
fn twin_json(
    python: &Path,
    script: &Path,
    args: &[String],
) -> anyhow::Result<Result<serde_json::Value, String>> {
    let out = Command::new(python)
        .arg(script)
        .args(args)
        .output()
        .with_context(|| format!("cannot run {}", python.display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().rev().find(|l| !l.trim().is_empty());
    let parsed: Option<serde_json::Value> = last.and_then(|l| serde_json::from_str(l).ok());
    match parsed {
        Some(v) => match v.get("error").and_then(|e| e.as_str()) {
            Some(e) => Ok(Err(e.to_string())),
            None if out.status.success() => Ok(Ok(v)),
            None => Ok(Err(format!("twin exited with {}", out.status))),
        },
        None => Ok(Err(format!(
            "twin exited with {} and printed no result: {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        ))),
    }
}

fn phases_from(v: &serde_json::Value) -> StepPhases {
    let get = |k: &str| {
        v.get(k)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(f64::NAN)
    };
    StepPhases {
        forward: get("forward"),
        loss: get("loss"),
        backward: get("backward"),
        clip: get("clip"),
        optimizer: get("optimizer"),
    }
}

fn phase_cell(p: &StepPhases, steps: usize) -> String {
    let ms = |s: f64| s * 1e3 / steps.max(1) as f64;
    format!(
        "{:.1} / {:.1} / {:.1} / {:.2} / {:.2}",
        ms(p.forward),
        ms(p.loss),
        ms(p.backward),
        ms(p.clip),
        ms(p.optimizer)
    )
}

/// The scenes the batches are cut from: a dataset's, shuffled by the seed, or synthetic ones.
fn scenes(
    args: &BenchTrainArgs,
    sample: &SampleConfig,
) -> anyhow::Result<Vec<ppt_forecast::Scene>> {
    let need = args.batch_scenes.max(1) * args.batches.max(1);
    if args.data.is_empty() {
        return Ok(synthetic_training_scenes(sample, args.agents, need, 2));
    }
    let table = read_datasets(&args.data)?;
    let mut all: Vec<_> = build_scenes(&table, sample)
        .into_iter()
        .filter(|s| s.num_targets() > 0)
        .collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    all.shuffle(&mut rng);
    all.truncate(need);
    Ok(all)
}

/// Runs `ppt bench train`.
pub fn run(args: BenchTrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(args.steps > 0, "--steps must be at least 1");
    if let Some(t) = args.threads {
        anyhow::ensure!(t > 0, "--threads must be at least 1");
        // Before the first tensor op: candle sizes its element-wise pool once, at first use, and
        // reads RAYON_NUM_THREADS at every matrix product (main.rs gives rayon's global pool
        // every core).
        std::env::set_var("CANDLE_NUM_THREADS", t.to_string());
        std::env::set_var("RAYON_NUM_THREADS", t.to_string());
    }
    let threads = candle_threads();
    let work = match &args.keep {
        Some(dir) => dir.clone(),
        None => std::env::temp_dir().join(format!("ppt-bench-train-{}", std::process::id())),
    };
    std::fs::create_dir_all(&work).with_context(|| format!("cannot create {}", work.display()))?;
    let result = run_in(&args, threads, &work);
    if args.keep.is_none() {
        let _ = std::fs::remove_dir_all(&work);
    }
    result
}

fn run_in(args: &BenchTrainArgs, t: usize, work: &Path) -> anyhow::Result<()> {
    let script = match &args.twin {
        Some(p) => p.clone(),
        None => {
            let p = work.join("twin.py");
            std::fs::write(&p, TWIN_SOURCE)
                .with_context(|| format!("cannot write {}", p.display()))?;
            p
        }
    };
    let torch = match twin_json(&args.python, &script, &["probe".into()]) {
        Ok(Ok(v)) => Ok(v
            .get("torch")
            .and_then(|t| t.as_str())
            .unwrap_or("?")
            .to_string()),
        Ok(Err(e)) => Err(e),
        Err(e) => Err(format!("{e:#}")),
    };
    let sample = SampleConfig::default();
    let cfg = TrainConfig::default();
    let scenes = scenes(args, &sample)?;
    let batches = training_batches(&scenes, &sample, args.batch_scenes, args.batches)?;
    let agents: Vec<usize> = batches.iter().map(|b| b.num_agents).collect();
    println!(
        "batches: {} x {} scenes, {} agents each (padded), {}; lr {} constant, weight decay {}, \
         clip {}; {} warmup + {} timed steps",
        batches.len(),
        args.batch_scenes,
        agents
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join("/"),
        if args.data.is_empty() {
            "synthetic"
        } else {
            "from --data"
        },
        cfg.lr,
        cfg.weight_decay,
        cfg.clip_norm,
        args.warmup,
        args.steps
    );
    match &torch {
        Ok(v) => println!("torch {v} ({})", args.python.display()),
        Err(e) => println!(
            "torch: not available with {} ({e}); {INSTALL_HINT}",
            args.python.display()
        ),
    }
    println!(
        "{:<6} {:>10} {:>7} {:>12} {:>12} {:>12} {:>13}",
        "size", "params", "threads", "candle sps", "torch sps", "candle/torch", "outputs match"
    );
    let mut notes = Vec::new();
    for &size in &args.size {
        let model = ForecastModel::new(size.config(&sample), args.seed, &Device::Cpu)?;
        let anchors = ppt_forecast::anchors::fit_anchors(&scenes, &sample, model.config.modes, 0);
        model.set_anchors(&anchors)?;
        let initial = model.params.snapshot()?;
        let dir = work.join(size.name());
        write_twin_inputs(&dir, &model, &batches, &cfg)?;
        let twin = torch.as_ref().ok().map(|_| Twin {
            python: &args.python,
            script: &script,
            dir: &dir,
        });
        let matched = match &twin {
            Some(tw) => {
                let (cell, note) = tw.check()?;
                notes.push(format!("{}: {note}", size.name()));
                cell
            }
            None => "-".into(),
        };
        for round in 1..=args.rounds.max(1) {
            model
                .params
                .restore(&initial, Path::new("(initial weights)"))?;
            let c = time_training(&model, &batches, &cfg, args.warmup, args.steps)?;
            let torch_run = match &twin {
                Some(tw) => match tw.bench(args.steps, args.warmup, t)? {
                    Ok(r) => Some(r),
                    Err(e) => {
                        notes.push(format!("{}: twin bench failed: {e}", size.name()));
                        None
                    }
                },
                None => None,
            };
            let (tsps, ratio) = match &torch_run {
                Some(r) => (
                    format!("{:.0}", r.samples_per_s),
                    format!("{:.2}x", c.samples_per_s() / r.samples_per_s.max(1e-9)),
                ),
                None => ("-".into(), "-".into()),
            };
            println!(
                "{:<6} {:>10} {:>7} {:>12.0} {:>12} {:>12} {:>13}",
                size.name(),
                model.params.num_parameters(),
                t,
                c.samples_per_s(),
                tsps,
                ratio,
                matched
            );
            let round = if args.rounds > 1 {
                format!(" round {round}")
            } else {
                String::new()
            };
            notes.push(format!(
                "{}{round}: ms/step forward / loss / backward / clip / optimizer: candle {}{}",
                size.name(),
                phase_cell(&c.phases, c.steps),
                torch_run
                    .as_ref()
                    .map(|r| format!(", torch {}", phase_cell(&r.phases, r.steps)))
                    .unwrap_or_default()
            ));
        }
    }
    for l in &notes {
        println!("{l}");
    }
    Ok(())
}
