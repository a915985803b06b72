//! Writing a study: `report.md` (tables in the paper's layout, gains in %, noise flags),
//! `report.html` (the same as one self-contained page, see [`crate::study::html`]),
//! `results.json` (every per-seed number and the configuration), one text-free PNG per table
//! (first column, mean ± std per row, rows in table order) and one PNG per example scene
//! (`sceneN.png`, see [`crate::study::examples`]).

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::study::config::StudyConfig;
use crate::study::html;
use crate::study::run::StudyResult;
use crate::study::table::Table;
use crate::ExperimentError;

pub(crate) fn io_err(path: &Path, e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::Setup {
        what: format!("writing {}", path.display()),
        detail: e.to_string(),
    }
}

/// Bar chart of a table's first column: one bar per row (mean) with a ±std whisker.
pub fn plot_table(path: &Path, table: &Table) -> Result<(), ExperimentError> {
    let cells: Vec<(f64, f64)> = table
        .cells
        .iter()
        .filter_map(|r| r.first())
        .map(|c| (c.mean(), c.std()))
        .filter(|(m, _)| m.is_finite())
        .collect();
    let top = cells
        .iter()
        .map(|(m, s)| m + s)
        .fold(0.0f64, f64::max)
        .max(1e-6)
        * 1.1;
    let root = BitMapBackend::new(path, (640, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| io_err(path, e))?;
    let n = cells.len().max(1) as f64;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(0.0..n, 0.0..top)
        .map_err(|e| io_err(path, e))?;
    let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (i, (m, s)) in cells.iter().enumerate() {
        let x = i as f64;
        let colour = palette[i % palette.len()];
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x + 0.15, 0.0), (x + 0.85, *m)],
                colour.mix(0.6).filled(),
            )))
            .map_err(|e| io_err(path, e))?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x + 0.5, (m - s).max(0.0)), (x + 0.5, m + s)],
                BLACK.stroke_width(2),
            )))
            .map_err(|e| io_err(path, e))?;
    }
    root.present().map_err(|e| io_err(path, e))?;
    Ok(())
}

/// The paragraphs that open a study's report (Markdown inline text): seeds, forecaster, data.
fn intro(cfg: &StudyConfig, seconds: f64) -> Vec<String> {
    let mut out = vec![format!(
        "Seeds: {:?} (simulated worlds, label subsets and initialisations are drawn from \
         each; KITTI data is the same for every seed). Forecaster: {} Hz, {} past / {} future \
         steps, model {:?} (d_model {}), {} modes, {} epochs (finetuning {} epochs at lr x{}{}), training scenes on {} grid phase(s). Wall time {:.0} s.",
        cfg.seeds,
        cfg.forecast.hz,
        cfg.forecast.past_steps,
        cfg.forecast.future_steps,
        cfg.forecast.size,
        cfg.forecast
            .model_config(&ppt_forecast::SampleConfig::default())
            .d_model,
        cfg.forecast.modes,
        cfg.forecast.epochs,
        cfg.forecast.finetune_epochs,
        cfg.forecast.finetune_lr_scale,
        if cfg.forecast.finetune_distill {
            ", distilled from the pretrained model"
        } else {
            ""
        },
        cfg.forecast.phases,
        seconds,
    )];
    if let Some(sim) = &cfg.sim {
        out.push(format!(
            "Simulated data: scenarios {:?}, {} s per world, {} training + {} validation worlds per \
             scenario and seed, detectors {:?}, trackers {:?}.",
            sim.scenarios, sim.seconds, sim.train_worlds, sim.val_worlds, sim.detectors, sim.trackers
        ));
    }
    if let Some(k) = &cfg.kitti {
        out.push(format!(
            "KITTI: labelled train sequences minus validation sequences {:?}; pseudo-labels from \
             PC3T and {:?} on PointRCNN over every non-validation sequence.",
            k.val_sequences, k.trackers
        ));
    }
    out
}

/// Writes the report into `dir` (`report.md`, `report.html`, `results.json`, one PNG per table
/// and per example scene) and returns the paths written.
pub fn write_report(
    dir: &Path,
    cfg: &StudyConfig,
    quick: bool,
    result: &StudyResult,
    seconds: f64,
) -> Result<Vec<PathBuf>, ExperimentError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let mut written = Vec::new();
    let title = format!("{}{}", cfg.name, if quick { " (quick)" } else { "" });
    let paragraphs = intro(cfg, seconds);
    let mut md = format!("# {title}\n\n");
    let mut page = format!("<h1>{}</h1>\n", html::escape(&title));
    for p in &paragraphs {
        md += &format!("{p}\n\n");
        page += &format!("<p class=\"meta\">{}</p>\n", html::inline(p));
    }
    for (i, t) in result.tables.iter().enumerate() {
        let name = format!("table{}.png", i + 1);
        let png = dir.join(&name);
        plot_table(&png, t)?;
        let caption = format!(
            "bars: `{}` per row, in table order; whiskers ±1 std",
            t.columns.first().map_or("", String::as_str)
        );
        md += &t.markdown();
        md += &format!("\n![{}]({name}) ({caption})\n\n", t.title);
        let bytes = std::fs::read(&png).map_err(|e| io_err(&png, e))?;
        page += &format!("<h2>{}</h2>\n", html::inline(&t.title));
        page += &html::table(t);
        page += &html::figure(&bytes, &t.title, &caption);
        written.push(png);
    }
    if !result.examples.is_empty() {
        md += "## Example scenes\n\n";
        page += "<h2>Example scenes</h2>\n<div class=\"scenes\">\n";
        for (i, ex) in result.examples.iter().enumerate() {
            let name = format!("scene{}.png", i + 1);
            let path = dir.join(&name);
            let png = ex.png()?;
            std::fs::write(&path, &png).map_err(|e| io_err(&path, e))?;
            md += &format!("![{}]({name})\n{}\n\n", ex.scene.title, ex.caption);
            page += &html::figure(&png, &ex.scene.title, &ex.caption);
            written.push(path);
        }
        page += "</div>\n";
    }
    if !result.notes.is_empty() {
        notes_section("Data", &result.notes, &mut md, &mut page);
    }
    let value = serde_json::json!({
        "config": cfg,
        "quick": quick,
        "wall_time_s": seconds,
        "tables": result.tables,
        "notes": result.notes,
        "extra": result.extra,
    });
    write_files(dir, &title, &md, &page, &value, &mut written)?;
    Ok(written)
}

/// Appends a section of notes, one list item each, to the Markdown and the HTML of a report.
pub(crate) fn notes_section(heading: &str, notes: &[String], md: &mut String, page: &mut String) {
    *md += &format!("## {heading}\n\n");
    *page += &format!("<h2>{}</h2>\n<ul class=\"notes\">\n", html::escape(heading));
    for n in notes {
        *md += &format!("- {n}\n");
        *page += &format!("<li>{}</li>\n", html::inline(n));
    }
    *page += "</ul>\n";
}

/// Writes a study's `report.md`, `report.html` (the page around `page`) and `results.json`
/// into `dir`, adding their paths to `written`.
pub(crate) fn write_files(
    dir: &Path,
    title: &str,
    md: &str,
    page: &str,
    results: &serde_json::Value,
    written: &mut Vec<PathBuf>,
) -> Result<(), ExperimentError> {
    let report = dir.join("report.md");
    std::fs::write(&report, md).map_err(|e| io_err(&report, e))?;
    written.push(report);
    let report = dir.join("report.html");
    std::fs::write(&report, html::page(title, page)).map_err(|e| io_err(&report, e))?;
    written.push(report);
    let json = dir.join("results.json");
    let text = serde_json::to_string_pretty(results).map_err(|e| io_err(&json, e))?;
    std::fs::write(&json, text).map_err(|e| io_err(&json, e))?;
    written.push(json);
    Ok(())
}
