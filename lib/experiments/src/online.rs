//! The online-loop study (`kind = "online"`, issue #18): a long simulated drive through the
//! live nodes, once with the trainer closing the loop and once with the starting model fixed,
//! scored against the drive's ground truth window by window. This module holds the study's
//! configuration, its per-window results and the report (tables, plots); `ppt experiment`
//! runs the nodes (they need DDS, which this crate does not know).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::study::html;
use crate::study::report::{io_err, notes_section, write_files};
use crate::study::table::{gain_percent, Better, Table};
use crate::ExperimentError;

/// Whether a study file's text is an online study's (`kind = "online"`); text that does not
/// parse is not (the other studies' parser names the problem).
pub fn is_online(text: &str) -> bool {
    toml::from_str::<toml::Value>(text)
        .ok()
        .and_then(|v| {
            v.get("kind")
                .and_then(|k| k.as_str())
                .map(|k| k == "online")
        })
        .unwrap_or(false)
}

/// One online study file (`experiments/online.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineStudyConfig {
    /// Title of the report.
    pub name: String,
    /// Always `online`.
    pub kind: String,
    /// Seeds: each draws its own drive (and the trainer's rounds).
    pub seeds: Vec<u64>,
    /// Length of the scoring windows on the time axis, seconds.
    pub window_s: f64,
    /// The starting model: trained on pseudo-labels of another scenario.
    pub start: StartModel,
    /// The drive the live nodes see.
    pub drive: Drive,
    /// `ppt node trainer` parameters (`NAME = VALUE`), over the node's defaults.
    #[serde(default)]
    pub trainer: BTreeMap<String, toml::Value>,
    /// `--quick` overrides.
    #[serde(default)]
    pub quick: OnlineQuick,
}

/// How the starting model is trained (`ppt sim`, `ppt run --model cv`, `ppt train`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartModel {
    /// Scenario of its drives (another one than the study drive's).
    pub scenario: String,
    /// Number of drives (seeds 101, 102, ...).
    pub drives: usize,
    /// Length of each drive, seconds.
    pub seconds: f64,
    /// Training epochs.
    pub epochs: usize,
    /// Distance between scene times, steps.
    pub stride: usize,
}

/// The study drive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Drive {
    /// Scenario.
    pub scenario: String,
    /// Length, seconds.
    pub seconds: f64,
    /// Built-in detector profile (the simulated detector and the tracker's profile).
    pub detector: String,
    /// Seconds of tracks per part the recorder commits.
    pub shard_seconds: f64,
    /// Playback rate (1: real time, so the trainer's rounds take the time they would).
    pub rate: f64,
}

/// Overrides applied with `--quick`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OnlineQuick {
    /// Seeds.
    pub seeds: Option<Vec<u64>>,
    /// Drive length, seconds.
    pub seconds: Option<f64>,
    /// Starting drives' length, seconds.
    pub start_seconds: Option<f64>,
    /// Starting model's epochs.
    pub start_epochs: Option<usize>,
    /// Scoring window, seconds.
    pub window_s: Option<f64>,
    /// Seconds per part.
    pub shard_seconds: Option<f64>,
}

fn invalid(what: String) -> ExperimentError {
    ExperimentError::InvalidInput { what }
}

impl OnlineStudyConfig {
    /// Parses an online study file; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ExperimentError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ExperimentError::Setup {
            what: format!("study config {origin}"),
            detail: e.to_string(),
        })?;
        if cfg.kind != "online" {
            return Err(invalid(format!(
                "{origin}: kind {:?} is not an online study",
                cfg.kind
            )));
        }
        if cfg.seeds.len() < 3 {
            return Err(invalid(format!(
                "{origin}: a study runs at least 3 seeds, got {}",
                cfg.seeds.len()
            )));
        }
        cfg.check(origin)?;
        Ok(cfg)
    }

    /// The numbers a run needs are positive and finite, and the drive outlasts a window.
    fn check(&self, origin: &str) -> Result<(), ExperimentError> {
        let positive = [
            ("window_s", self.window_s),
            ("start.seconds", self.start.seconds),
            ("drive.seconds", self.drive.seconds),
            ("drive.shard_seconds", self.drive.shard_seconds),
            ("drive.rate", self.drive.rate),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(format!(
                    "{origin}: {name} must be a positive number, got {v}"
                )));
            }
        }
        if self.start.drives < 2 || self.start.epochs == 0 || self.start.stride == 0 {
            return Err(invalid(format!(
                "{origin}: start.drives must be at least 2 (`ppt train` validates on one of \
                 them), start.epochs and start.stride at least 1"
            )));
        }
        if self.window_s > self.drive.seconds {
            return Err(invalid(format!(
                "{origin}: window_s {} is longer than the drive ({} s)",
                self.window_s, self.drive.seconds
            )));
        }
        Ok(())
    }

    /// The configuration with the `[quick]` overrides applied (checked again).
    pub fn quick(&self) -> Result<Self, ExperimentError> {
        let q = &self.quick;
        let mut c = self.clone();
        if let Some(v) = &q.seeds {
            c.seeds = v.clone();
        }
        if let Some(v) = q.seconds {
            c.drive.seconds = v;
        }
        if let Some(v) = q.start_seconds {
            c.start.seconds = v;
        }
        if let Some(v) = q.start_epochs {
            c.start.epochs = v;
        }
        if let Some(v) = q.window_s {
            c.window_s = v;
        }
        if let Some(v) = q.shard_seconds {
            c.drive.shard_seconds = v;
        }
        c.check("the [quick] variant")?;
        Ok(c)
    }

    /// The trainer parameters as `NAME:=VALUE` (strings unquoted, arrays as YAML flow lists).
    pub fn trainer_params(&self) -> Vec<String> {
        self.trainer
            .iter()
            .map(|(k, v)| match v {
                toml::Value::String(s) => format!("{k}:={s}"),
                other => format!("{k}:={other}"),
            })
            .collect()
    }
}

/// The scores of one window of the drive.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowScore {
    /// Start of the window, seconds from the drive's first ground truth.
    pub start_s: f64,
    /// End-to-end minADE6 of the forecasts made in the window (NaN: none scored).
    pub min_ade: f64,
    /// End-to-end minFDE6 (NaN: none with a whole future).
    pub min_fde: f64,
    /// Forecasts scored on minADE6.
    pub ade_count: usize,
    /// Forecasts scored on minFDE6.
    pub fde_count: usize,
}

/// One seed's run of both arms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRun {
    /// The seed.
    pub seed: u64,
    /// The loop's windows.
    pub with_loop: Vec<WindowScore>,
    /// The fixed starting model's windows.
    pub without: Vec<WindowScore>,
    /// Whole drive, loop: (minADE6, minFDE6).
    pub whole_loop: (f64, f64),
    /// Whole drive, fixed model.
    pub whole_without: (f64, f64),
    /// When each registry version forecast its first frame: (seconds from the drive's start,
    /// version), version 1 first.
    pub versions: Vec<(f64, u32)>,
    /// Frames each version forecast.
    pub frames_by_version: BTreeMap<u32, u64>,
    /// Trainer rounds that made a version.
    pub accepted: usize,
    /// Trainer rounds whose candidate the gate refused.
    pub rejected: usize,
    /// Trainer rounds that failed (training or scoring error).
    pub failed: usize,
    /// `/predictions` frames of each arm (loop, fixed) and `/tracks` frames of each.
    pub frames: [u64; 4],
}

/// Mean and sample std of the finite values.
fn mean_std(values: &[f64]) -> (f64, f64, usize) {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, 0.0, 0);
    }
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let s = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    } else {
        0.0
    };
    (m, s, v.len())
}

/// Per window over seeds: (start_s, loop ADE, fixed ADE, loop FDE, fixed FDE) means (each of
/// the finite values) and stds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowSummary {
    /// Window start, seconds.
    pub start_s: f64,
    /// Mean, std of the loop's minADE6.
    pub loop_ade: (f64, f64),
    /// Mean, std of the fixed model's minADE6.
    pub fixed_ade: (f64, f64),
    /// Mean, std of the loop's minFDE6.
    pub loop_fde: (f64, f64),
    /// Mean, std of the fixed model's minFDE6.
    pub fixed_fde: (f64, f64),
}

/// The windows of every seed, summarised over the seeds (windows by index; every seed's drive
/// has the same length).
pub fn summarise(runs: &[SeedRun]) -> Vec<WindowSummary> {
    let n = runs
        .iter()
        .map(|r| r.with_loop.len().min(r.without.len()))
        .min()
        .unwrap_or(0);
    (0..n)
        .map(|k| {
            let col = |f: &dyn Fn(&SeedRun) -> f64| {
                let (m, s, _) = mean_std(&runs.iter().map(f).collect::<Vec<_>>());
                (m, s)
            };
            WindowSummary {
                start_s: runs[0].with_loop[k].start_s,
                loop_ade: col(&|r| r.with_loop[k].min_ade),
                fixed_ade: col(&|r| r.without[k].min_ade),
                loop_fde: col(&|r| r.with_loop[k].min_fde),
                fixed_fde: col(&|r| r.without[k].min_fde),
            }
        })
        .collect()
}

/// The first window from which the loop's mean minADE6 is below the fixed model's in every
/// later window with scores (its start, seconds), if any.
pub fn pays_off_from(summary: &[WindowSummary]) -> Option<f64> {
    let scored: Vec<&WindowSummary> = summary
        .iter()
        .filter(|w| w.loop_ade.0.is_finite() && w.fixed_ade.0.is_finite())
        .collect();
    let mut from = None;
    for w in scored.iter().rev() {
        if w.loop_ade.0 < w.fixed_ade.0 {
            from = Some(w.start_s);
        } else {
            break;
        }
    }
    from
}

/// A text-free line plot over the drive: the loop (blue) and the fixed model (red), mean over
/// seeds with a band of ±1 std, and a grey tick at the bottom where any seed's forecaster
/// swapped in a new version. Returns the spacing of its horizontal grid lines, metres.
pub fn plot_over_time(
    path: &Path,
    summary: &[WindowSummary],
    window_s: f64,
    value: impl Fn(&WindowSummary) -> ((f64, f64), (f64, f64)),
    swaps: &[f64],
) -> Result<f64, ExperimentError> {
    let end = summary.last().map_or(1.0, |w| w.start_s + window_s);
    let top = summary
        .iter()
        .flat_map(|w| {
            let (a, b) = value(w);
            [a.0 + a.1, b.0 + b.1]
        })
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-6)
        * 1.1;
    let root = BitMapBackend::new(path, (720, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| io_err(path, e))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(0.0..end, 0.0..top)
        .map_err(|e| io_err(path, e))?;
    // Grid (the plots carry no text): a line every `grid_step_m(top)` metres from 0, and at
    // every window's start.
    let step = grid_step_m(top);
    let grey = RGBColor(215, 215, 215);
    let mut y = 0.0;
    while y <= top {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(0.0, y), (end, y)],
                grey.stroke_width(if y == 0.0 { 2 } else { 1 }),
            )))
            .map_err(|e| io_err(path, e))?;
        y += step;
    }
    for w in summary {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(w.start_s, 0.0), (w.start_s, top)],
                grey.stroke_width(1),
            )))
            .map_err(|e| io_err(path, e))?;
    }
    for s in swaps {
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(*s, 0.0), (*s, top * 0.06)],
                RGBColor(60, 60, 60).stroke_width(3),
            )))
            .map_err(|e| io_err(path, e))?;
    }
    for (pick, colour) in [(0usize, BLUE), (1, RED)] {
        let points: Vec<(f64, (f64, f64))> = summary
            .iter()
            .map(|w| {
                let (a, b) = value(w);
                (w.start_s + window_s / 2.0, if pick == 0 { a } else { b })
            })
            .filter(|(_, (m, _))| m.is_finite())
            .collect();
        let mut band: Vec<(f64, f64)> = points.iter().map(|(x, (m, s))| (*x, m + s)).collect();
        band.extend(
            points
                .iter()
                .rev()
                .map(|(x, (m, s))| (*x, (m - s).max(0.0))),
        );
        if band.len() >= 3 {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    colour.mix(0.15).filled(),
                )))
                .map_err(|e| io_err(path, e))?;
        }
        chart
            .draw_series(LineSeries::new(
                points.iter().map(|(x, (m, _))| (*x, *m)),
                colour.stroke_width(3),
            ))
            .map_err(|e| io_err(path, e))?;
        chart
            .draw_series(
                points
                    .iter()
                    .map(|(x, (m, _))| Circle::new((*x, *m), 4, colour.filled())),
            )
            .map_err(|e| io_err(path, e))?;
    }
    root.present().map_err(|e| io_err(path, e))?;
    Ok(step)
}

/// The grid's spacing for a plot that reaches `top` metres: 0.25, 0.5, 1, 2 or 5 m, the
/// smallest that draws at most 10 lines.
pub fn grid_step_m(top: f64) -> f64 {
    [0.25, 0.5, 1.0, 2.0, 5.0]
        .into_iter()
        .find(|s| top / s <= 10.0)
        .unwrap_or(10.0)
}

fn metric(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

fn pm((m, s): (f64, f64)) -> String {
    if m.is_finite() {
        format!("{m:.3} ± {s:.3}")
    } else {
        "-".into()
    }
}

/// The loop's gain over the fixed model, positive when its error is lower (as the tables').
fn gain(with: f64, without: f64) -> String {
    if with.is_finite() && without.is_finite() && without > 0.0 {
        // `+ 0.0` turns the -0 of equal errors into 0.
        format!("{:+.1}%", gain_percent(with, without, Better::Lower) + 0.0)
    } else {
        "-".into()
    }
}

/// Writes `report.md`, `report.html`, `results.json` and the two plots into `dir`; returns the
/// paths written. `intro` opens the report (what was run, Markdown inline text).
pub fn write_online_report(
    dir: &Path,
    cfg: &OnlineStudyConfig,
    quick: bool,
    runs: &[SeedRun],
    intro: &[String],
    seconds: f64,
) -> Result<Vec<PathBuf>, ExperimentError> {
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let summary = summarise(runs);
    let title = format!("{}{}", cfg.name, if quick { " (quick)" } else { "" });
    let mut md = format!("# {title}\n\n");
    let mut page = format!("<h1>{}</h1>\n", html::escape(&title));
    let mut paragraphs = intro.to_vec();
    paragraphs.push(format!("Wall time {seconds:.0} s."));
    for p in &paragraphs {
        md += &format!("{p}\n\n");
        page += &format!("<p class=\"meta\">{}</p>\n", html::inline(p));
    }

    let mut whole = Table::new(
        "Whole drive, end to end (mean ± std over seeds)",
        &[("minADE6", Better::Lower), ("minFDE6", Better::Lower)],
        Some(0),
    );
    for r in runs {
        whole.push(
            "fixed starting model",
            &[r.whole_without.0, r.whole_without.1],
        );
        whole.push("with the loop", &[r.whole_loop.0, r.whole_loop.1]);
    }
    md += &whole.markdown();
    md += "\n";
    page += &format!("<h2>{}</h2>\n", html::inline(&whole.title));
    page += &html::table(&whole);

    let head = format!(
        "## Over the drive ({} s windows, mean ± std over seeds; gain: % lower error with the loop)\n\n| from (s) | minADE6 loop | fixed | gain | minFDE6 loop | fixed | gain |\n| --- | --- | --- | --- | --- | --- | --- |\n",
        cfg.window_s
    );
    md += &head;
    let mut rows_html = String::from(
        "<table>\n<tr><th>from (s)</th><th>minADE6 loop</th><th>fixed</th><th>gain</th><th>minFDE6 loop</th><th>fixed</th><th>gain</th></tr>\n",
    );
    for w in &summary {
        let cells = [
            format!("{:.0}", w.start_s),
            pm(w.loop_ade),
            pm(w.fixed_ade),
            gain(w.loop_ade.0, w.fixed_ade.0),
            pm(w.loop_fde),
            pm(w.fixed_fde),
            gain(w.loop_fde.0, w.fixed_fde.0),
        ];
        md += &format!("| {} |\n", cells.join(" | "));
        rows_html += &format!(
            "<tr>{}</tr>\n",
            cells
                .iter()
                .map(|c| format!("<td>{}</td>", html::escape(c)))
                .collect::<String>()
        );
    }
    rows_html += "</table>\n";
    page += &format!(
        "<h2>Over the drive ({} s windows, mean ± std over seeds; gain: % lower error with the loop)</h2>\n{rows_html}",
        cfg.window_s
    );

    let swaps: Vec<f64> = runs
        .iter()
        .flat_map(|r| r.versions.iter().skip(1).map(|(t, _)| *t))
        .collect();
    let mut written = Vec::new();
    for (name, what, pick) in [
        ("min_ade.png", "minADE6", 0usize),
        ("min_fde.png", "minFDE6", 1),
    ] {
        let path = dir.join(name);
        let step = plot_over_time(
            &path,
            &summary,
            cfg.window_s,
            |w| {
                if pick == 0 {
                    (w.loop_ade, w.fixed_ade)
                } else {
                    (w.loop_fde, w.fixed_fde)
                }
            },
            &swaps,
        )?;
        let caption = format!(
            "{what} of the live forecasts per {} s window (vertical lines) over the {} s drive, \
             from 0 m with a horizontal line every {} m: blue with the loop, red the fixed \
             starting model, bands ±1 std over seeds; dark ticks at the bottom: a new version \
             swapped in (any seed)",
            cfg.window_s, cfg.drive.seconds, step
        );
        md += &format!("\n![{what} over the drive]({name}) ({caption})\n");
        let bytes = std::fs::read(&path).map_err(|e| io_err(&path, e))?;
        page += &html::figure(&bytes, &format!("{what} over the drive"), &caption);
        written.push(path);
    }

    let mut notes = Vec::new();
    match pays_off_from(&summary) {
        Some(t) => notes.push(format!(
            "The loop's mean minADE6 is below the fixed model's in every window from {t:.0} s \
             of driving on."
        )),
        None => notes.push(
            "The loop's mean minADE6 is not below the fixed model's in the last window.".into(),
        ),
    }
    for r in runs {
        let first = r
            .versions
            .get(1)
            .map_or("no version swapped in".to_string(), |(t, v)| {
                format!("v{v:04} live from {t:.1} s")
            });
        notes.push(format!(
            "Seed {}: {} versions forecast ({}), {first}; trainer rounds {} accepted, {} rejected, {} failed; \
             /predictions frames {} (loop) and {} (fixed) for {} and {} /tracks frames; whole \
             drive minADE6 {} (loop) vs {} (fixed).",
            r.seed,
            r.frames_by_version.len(),
            r.frames_by_version
                .iter()
                .map(|(v, n)| format!("v{v:04} {n}"))
                .collect::<Vec<_>>()
                .join(", "),
            r.accepted,
            r.rejected,
            r.failed,
            r.frames[0],
            r.frames[1],
            r.frames[2],
            r.frames[3],
            metric(r.whole_loop.0),
            metric(r.whole_without.0),
        ));
    }
    md += "\n";
    notes_section("Runs", &notes, &mut md, &mut page);
    let value = serde_json::json!({
        "config": cfg,
        "quick": quick,
        "wall_time_s": seconds,
        "tables": [whole],
        "windows": summary,
        "pays_off_from_s": pays_off_from(&summary),
        "runs": runs,
    });
    write_files(dir, &title, &md, &page, &value, &mut written)?;
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(start_s: f64, ade: f64) -> WindowScore {
        WindowScore {
            start_s,
            min_ade: ade,
            min_fde: 2.0 * ade,
            ade_count: 10,
            fde_count: 5,
        }
    }

    fn run(seed: u64, with: &[f64], without: &[f64]) -> SeedRun {
        SeedRun {
            seed,
            with_loop: with
                .iter()
                .enumerate()
                .map(|(k, a)| window(10.0 * k as f64, *a))
                .collect(),
            without: without
                .iter()
                .enumerate()
                .map(|(k, a)| window(10.0 * k as f64, *a))
                .collect(),
            whole_loop: (1.0, 2.0),
            whole_without: (1.2, 2.4),
            versions: vec![(0.0, 1), (12.5, 2)],
            frames_by_version: BTreeMap::from([(1, 120), (2, 80)]),
            accepted: 1,
            rejected: 2,
            failed: 0,
            frames: [200, 200, 200, 200],
        }
    }

    #[test]
    fn windows_are_summarised_over_seeds_and_the_payoff_found() {
        let runs = [
            run(1, &[1.0, 1.2, 0.8, 0.7], &[1.0, 1.0, 1.0, 1.0]),
            run(2, &[1.0, 0.8, 0.8, f64::NAN], &[1.0, 1.0, 1.0, 0.9]),
        ];
        let s = summarise(&runs);
        assert_eq!(s.len(), 4);
        assert_eq!(s[1].loop_ade.0, 1.0);
        assert!((s[1].loop_ade.1 - 0.08f64.sqrt()).abs() < 1e-12);
        // A window without a score in one seed is the mean of the others.
        assert_eq!(s[3].loop_ade, (0.7, 0.0));
        assert!((s[3].fixed_ade.0 - 0.95).abs() < 1e-12);
        // Window 1 ties (1.0 vs 1.0): the loop leads from window 2 on.
        assert_eq!(pays_off_from(&s), Some(20.0));
        let never = summarise(&[run(1, &[0.5, 1.5], &[1.0, 1.0])]);
        assert_eq!(pays_off_from(&never), None);
    }

    #[test]
    fn the_report_holds_every_window_and_both_plots() {
        let text = r#"
name = "t"
kind = "online"
seeds = [1, 2, 3]
window_s = 10.0
[start]
scenario = "highway"
drives = 2
seconds = 20.0
epochs = 1
stride = 2
[drive]
scenario = "urban"
seconds = 40.0
detector = "lidar_good"
shard_seconds = 8.0
rate = 1.0
[trainer]
every_parts = 2
gate = false
"#;
        let cfg = OnlineStudyConfig::from_toml(text, "t").unwrap();
        assert_eq!(cfg.trainer_params(), ["every_parts:=2", "gate:=false"]);
        let runs = [
            run(1, &[1.0, 1.2, 0.8, 0.7], &[1.0, 1.0, 1.0, 1.0]),
            run(2, &[1.0, 0.8, 0.8, 0.6], &[1.0, 1.0, 1.0, 0.9]),
        ];
        let dir = tempfile::tempdir().unwrap();
        let written =
            write_online_report(dir.path(), &cfg, false, &runs, &["intro".into()], 1.0).unwrap();
        assert_eq!(written.len(), 5);
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(
            md.contains("| 30 | 0.650 ± 0.071 | 0.950 ± 0.071 | +31.6% |"),
            "{md}"
        );
        assert!(md.contains("every window from 20 s"), "{md}");
        assert!(
            md.contains("| 0 | 1.000 ± 0.000 | 1.000 ± 0.000 | +0.0% |"),
            "{md}"
        );
        assert!(md.contains("v0002 live from 12.5 s"), "{md}");
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.path().join("results.json")).unwrap(),
        )
        .unwrap();
        assert_eq!(json["runs"].as_array().unwrap().len(), 2);
        assert_eq!(json["pays_off_from_s"], 20.0);
        for bad in [
            text.replace("window_s = 10.0", "window_s = 0.0"),
            text.replace("window_s = 10.0", "window_s = 100.0"),
            text.replace("kind = \"online\"", "kind = \"e2e\""),
            text.replace("seeds = [1, 2, 3]", "seeds = [1]"),
            text.replace("rate = 1.0", "rate = nan"),
            text.replace("drives = 2", "drives = 1"),
        ] {
            assert!(OnlineStudyConfig::from_toml(&bad, "t").is_err(), "{bad}");
        }
    }
}
