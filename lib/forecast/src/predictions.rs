//! Export of forecasts as a Parquet table: one row per (log, track, t0, mode, step) in `map`.

use std::path::Path;
use std::sync::Arc;

use arrow_array::{ArrayRef, Float64Array, Int32Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;

use crate::forecast::AgentForecast;
use crate::scene::Scene;
use crate::ForecastError;

/// Writes the forecasts of every target (agents with a ground-truth future) of `scenes`;
/// `forecasts` are in scene/agent order as a [`crate::Forecaster`] returns them.
pub fn write_predictions(
    path: &Path,
    scenes: &[Scene],
    forecasts: &[Vec<AgentForecast>],
) -> Result<usize, ForecastError> {
    let err = |problem: String| ForecastError::Output {
        path: path.to_path_buf(),
        problem,
    };
    let (mut log, mut track, mut t0, mut mode, mut prob, mut step, mut xs, mut ys) = (
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
        vec![],
    );
    for (scene, fc) in scenes.iter().zip(forecasts) {
        for (agent, f) in scene.agents.iter().zip(fc) {
            if agent.future.is_none() {
                continue;
            }
            for (m, traj) in f.modes.iter().enumerate() {
                for (k, p) in traj.iter().enumerate() {
                    let [x, y] = f.origin.to_map(*p);
                    log.push(scene.log.clone());
                    track.push(f.track_id);
                    t0.push(scene.t0_ns);
                    mode.push(m as i32);
                    prob.push(f.probabilities.get(m).copied().unwrap_or(0.0));
                    step.push(k as i32 + 1);
                    xs.push(x);
                    ys.push(y);
                }
            }
        }
    }
    let rows = log.len();
    let schema = Arc::new(Schema::new(vec![
        Field::new("log", DataType::Utf8, false),
        Field::new("track_id", DataType::Int64, false),
        Field::new("t0_ns", DataType::Int64, false),
        Field::new("mode", DataType::Int32, false),
        Field::new("probability", DataType::Float64, false),
        Field::new("step", DataType::Int32, false),
        Field::new("x", DataType::Float64, false),
        Field::new("y", DataType::Float64, false),
    ]));
    let columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(log)),
        Arc::new(Int64Array::from(track)),
        Arc::new(Int64Array::from(t0)),
        Arc::new(Int32Array::from(mode)),
        Arc::new(Float64Array::from(prob)),
        Arc::new(Int32Array::from(step)),
        Arc::new(Float64Array::from(xs)),
        Arc::new(Float64Array::from(ys)),
    ];
    let batch = RecordBatch::try_new(schema.clone(), columns).map_err(|e| err(e.to_string()))?;
    let file = std::fs::File::create(path).map_err(|e| ForecastError::io(path, e))?;
    let mut w = ArrowWriter::try_new(file, schema, None).map_err(|e| err(e.to_string()))?;
    w.write(&batch).map_err(|e| err(e.to_string()))?;
    w.close().map_err(|e| err(e.to_string()))?;
    Ok(rows)
}
