//! A text-free PNG of the training curves (no system fonts needed): training loss in blue and
//! validation minADE in red, each scaled to its own range, over epochs.

use std::path::Path;

use plotters::prelude::*;

use crate::train::EpochStats;
use crate::ForecastError;

fn scaled(values: &[f64]) -> Vec<f64> {
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = (hi - lo).max(1e-12);
    values.iter().map(|v| (v - lo) / span).collect()
}

/// Draws the curves of `epochs` into a 640x400 PNG at `path`.
pub fn plot_curves(path: &Path, epochs: &[EpochStats]) -> Result<(), ForecastError> {
    let err = |e: String| ForecastError::Output {
        path: path.to_path_buf(),
        problem: e,
    };
    let root = BitMapBackend::new(path, (640, 400)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let n = epochs.len().max(2) as f64;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(1.0..n, -0.05..1.05)
        .map_err(|e| err(e.to_string()))?;
    chart
        .plotting_area()
        .draw(&Rectangle::new(
            [(1.0, -0.05), (n, 1.05)],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(e.to_string()))?;
    let x: Vec<f64> = epochs.iter().map(|e| e.epoch as f64).collect();
    let train = scaled(&epochs.iter().map(|e| e.train_loss).collect::<Vec<_>>());
    let val = scaled(&epochs.iter().map(|e| e.val_min_ade).collect::<Vec<_>>());
    for (ys, colour) in [(train, BLUE), (val, RED)] {
        chart
            .draw_series(LineSeries::new(
                x.iter().copied().zip(ys),
                colour.stroke_width(2),
            ))
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
