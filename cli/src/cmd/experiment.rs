//! `ppt experiment CONFIG.toml... --out DIR [--quick]`: runs PPT studies (see `experiments/`).
//! One config writes `DIR/report.md`, `DIR/report.html`, `DIR/results.json` and the plots;
//! several write each study into `DIR/<config stem>/` and an index `DIR/report.md` (and
//! `DIR/report.html`, self-contained like each study's page) holding every study's tables, so
//! `ppt experiment experiments/*.toml --out DIR` reruns the whole suite into one report. An
//! online study (`kind = "online"`) runs the live nodes ([`super::experiment_online`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use ppt_experiments::study::{html, run_study, write_report, StudyConfig};

/// Arguments of `ppt experiment`.
#[derive(Args)]
pub struct ExperimentArgs {
    /// Study configurations (TOML), e.g. `experiments/annotation_efficiency_sim.toml`.
    #[arg(required = true)]
    configs: Vec<PathBuf>,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Apply each config's `[quick]` overrides (a few minutes on two cores).
    #[arg(long)]
    quick: bool,
}

impl ExperimentArgs {
    /// Runs the studies and writes their reports.
    pub fn run(self) -> anyhow::Result<()> {
        // An online study runs the nodes over DDS: only inside a loopback-only namespace.
        let mut online = false;
        for c in &self.configs {
            let text =
                std::fs::read_to_string(c).with_context(|| format!("reading {}", c.display()))?;
            online |= super::experiment_online::is_online(&text);
        }
        if online && !super::bench_pipeline::only_loopback()? {
            return super::bench_pipeline::reexec_in_netns(None);
        }
        if let [only] = self.configs.as_slice() {
            return run_one(only, &self.out, self.quick);
        }
        let start = Instant::now();
        let title = format!("PPT studies{}", if self.quick { " (quick)" } else { "" });
        let intro = format!(
            "Every study of `{}`, each in its own folder with its plots and `results.json`.",
            self.configs
                .iter()
                .map(|c| c.display().to_string())
                .collect::<Vec<_>>()
                .join("`, `")
        );
        let mut index = format!("# {title}\n\n{intro}\n\n");
        let mut page = format!(
            "<h1>{}</h1>\n<p class=\"meta\">{}</p>\n",
            html::escape(&title),
            html::inline(&intro)
        );
        for config in &self.configs {
            let stem = config
                .file_stem()
                .and_then(|s| s.to_str())
                .with_context(|| format!("config name {}", config.display()))?;
            let dir = self.out.join(stem);
            run_one(config, &dir, self.quick)?;
            let report = dir.join("report.md");
            let text = std::fs::read_to_string(&report)
                .with_context(|| format!("reading {}", report.display()))?;
            index += &nested_report(&text, stem);
            index += "\n";
            let study_page = dir.join("report.html");
            let text = std::fs::read_to_string(&study_page)
                .with_context(|| format!("reading {}", study_page.display()))?;
            let content = html::main_content(&text)
                .with_context(|| format!("{} is not a study page", study_page.display()))?;
            page += &html::nested(content, &format!("{stem}/report.html"), "the study's page");
        }
        let wall = format!(
            "Whole suite: {:.0} s wall time.",
            start.elapsed().as_secs_f64()
        );
        index += &format!("{wall}\n");
        page += &format!("<p class=\"meta\">{}</p>\n", html::escape(&wall));
        for (name, text) in [
            ("report.md", index),
            ("report.html", html::page(&title, &page)),
        ] {
            let path = self.out.join(name);
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
            println!("{}", path.display());
        }
        Ok(())
    }
}

/// Runs one study into `out`.
fn run_one(config: &Path, out: &Path, quick: bool) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
    if out.join("report.md").exists() {
        bail!(
            "{} already holds a report; choose a fresh --out",
            out.display()
        );
    }
    if super::experiment_online::is_online(&text) {
        return super::experiment_online::run(config, &text, out, quick);
    }
    let mut cfg = StudyConfig::from_toml(&text, &config.display().to_string())?;
    if quick {
        cfg = cfg.quick();
    }
    let start = Instant::now();
    let name = cfg.name.clone();
    let result = run_study(&cfg, &move |m| tracing::info!("{name}: {m}"))?;
    let written = write_report(out, &cfg, quick, &result, start.elapsed().as_secs_f64())?;
    for p in written {
        println!("{}", p.display());
    }
    Ok(())
}

/// A study's report as a section of the index: headings one level down, a link to the study's
/// own report, and plot and scene paths made relative to the index.
fn nested_report(text: &str, stem: &str) -> String {
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let line = line
            .replace("](table", &format!("]({stem}/table"))
            .replace("](scene", &format!("]({stem}/scene"));
        if line.starts_with('#') {
            out += "#";
        }
        out += &line;
        out += "\n";
        if i == 0 {
            out += &format!("\n([report]({stem}/report.md), [numbers]({stem}/results.json))\n");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::nested_report;

    #[test]
    fn nesting_demotes_headings_and_rebases_plots() {
        let got = nested_report(
            "# Study\n\n### T\n\n![T](table1.png) x\n![S](scene1.png)\n",
            "quality",
        );
        assert_eq!(
            got,
            "## Study\n\n([report](quality/report.md), [numbers](quality/results.json))\n\n\
             #### T\n\n![T](quality/table1.png) x\n![S](quality/scene1.png)\n"
        );
    }
}
