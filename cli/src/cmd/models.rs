//! `ppt models ...`: a model registry (the versions the online trainer makes, the live one, a
//! rollback) and the trainer without DDS (`watch`, what `ppt node trainer` runs, for scripts).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Subcommand;
use ppt_forecast::registry::{version_name, Registry};

/// Registry commands.
#[derive(Subcommand)]
pub enum ModelsCommand {
    /// Start a registry whose version 1 (live) is a model: `default` (the shipped one) or a
    /// model folder.
    Init {
        /// The registry folder (created).
        registry: PathBuf,
        /// The first version.
        #[arg(long, default_value = "default")]
        model: String,
    },
    /// Every version with its record; the live one marked `*`.
    List {
        /// The registry folder.
        registry: PathBuf,
    },
    /// Make version N live again (or any version: the forecasters following the registry
    /// switch to it between frames).
    Rollback {
        /// The registry folder.
        registry: PathBuf,
        /// The version number.
        version: u32,
    },
    /// The online trainer without a DDS node: `ppt node trainer`'s rounds, with the same
    /// parameters (`-p NAME:=VALUE`, see `ppt node trainer --help-params`), until `--rounds`
    /// rounds have finished.
    Watch {
        /// Rounds to run before exiting.
        #[arg(long, default_value_t = 1)]
        rounds: u64,
        /// Trainer parameters, `NAME:=VALUE` (as after `-p` for the node).
        #[arg(short = 'p', value_name = "NAME:=VALUE")]
        params: Vec<String>,
    },
}

impl ModelsCommand {
    /// Runs the command.
    pub fn run(self) -> Result<()> {
        match self {
            ModelsCommand::Init { registry, model } => {
                ppt_pipeline::trainer::init_registry(&registry, &model)?;
                println!("{}: v0001 live ({model})", registry.display());
                Ok(())
            }
            ModelsCommand::List { registry } => {
                let reg = Registry::open(&registry)?;
                let (live, _) = reg.current()?;
                for r in reg.versions()? {
                    println!(
                        "{} {} parent {} minADE6 {} (parent {}), {} parts trained, {} held out: {}",
                        if r.version == live { "*" } else { " " },
                        version_name(r.version),
                        r.parent.map_or("-".into(), version_name),
                        r.min_ade.map_or("-".into(), |v| format!("{v:.3}")),
                        r.parent_min_ade.map_or("-".into(), |v| format!("{v:.3}")),
                        r.trained_on.len(),
                        r.held_out.len(),
                        r.note
                    );
                }
                Ok(())
            }
            ModelsCommand::Rollback { registry, version } => {
                let reg = Registry::open(&registry)?;
                reg.set_current(version)?;
                println!("{}: {} live", registry.display(), version_name(version));
                Ok(())
            }
            ModelsCommand::Watch { rounds, params } => {
                let p = ppt_nodes::trainer_params(&params)?;
                let ppt = std::env::current_exe().context("finding the ppt binary")?;
                let mut stage = ppt_pipeline::TrainerStage::new(p, ppt)?;
                for d in stage.run_rounds(rounds)? {
                    println!("{d}");
                }
                Ok(())
            }
        }
    }
}
