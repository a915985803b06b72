//! Ground-truth forecasting frames from per-frame labels, the way av2's
//! `convert_forecast_labels` builds them: an object's future is its positions in the next
//! frames, up to the horizon, cut at the first frame where its track id is missing; objects
//! without any future and frames without any such object are dropped.

use serde::{Deserialize, Serialize};

use super::{E2eFrame, GtAgent};

/// One labelled object of a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelObject {
    /// Track id, unique within the log.
    pub track_id: String,
    /// AV2 category name.
    pub category: String,
    /// Position, map frame, metres.
    pub xy: [f64; 2],
}

/// All labels of one frame; consecutive frames are one forecasting step apart.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelFrame {
    /// Timestamp, nanoseconds.
    pub stamp_ns: i64,
    /// Ego position, map frame.
    pub ego: [f64; 2],
    /// Labelled objects.
    pub objects: Vec<LabelObject>,
}

/// The scored frames of one log (forecasts left empty): every frame with at least one object
/// that has a future of 1..=`horizon` steps.
pub fn gt_frames(log: &str, frames: &[LabelFrame], horizon: usize) -> Vec<E2eFrame> {
    let mut out = Vec::new();
    for (i, frame) in frames.iter().enumerate() {
        let gt: Vec<GtAgent> = frame
            .objects
            .iter()
            .filter_map(|o| {
                let future: Vec<[f64; 2]> = frames
                    .iter()
                    .skip(i + 1)
                    .take(horizon)
                    .map_while(|f| {
                        f.objects
                            .iter()
                            .find(|x| x.track_id == o.track_id)
                            .map(|x| x.xy)
                    })
                    .collect();
                (!future.is_empty()).then(|| GtAgent {
                    category: o.category.clone(),
                    current: o.xy,
                    future,
                })
            })
            .collect();
        if !gt.is_empty() {
            out.push(E2eFrame {
                log: log.to_string(),
                stamp_ns: frame.stamp_ns,
                ego: frame.ego,
                gt,
                preds: Vec::new(),
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obj(id: &str, x: f64) -> LabelObject {
        LabelObject {
            track_id: id.into(),
            category: "PEDESTRIAN".into(),
            xy: [x, 0.0],
        }
    }

    #[test]
    fn futures_stop_at_gaps_and_horizon() {
        let frames: Vec<LabelFrame> = [
            vec![obj("a", 0.0), obj("b", 10.0)],
            vec![obj("a", 1.0)],
            vec![obj("a", 2.0), obj("b", 12.0)],
            vec![obj("a", 3.0), obj("b", 13.0)],
            vec![obj("b", 14.0)],
        ]
        .into_iter()
        .enumerate()
        .map(|(i, objects)| LabelFrame {
            stamp_ns: i as i64,
            ego: [0.0, 0.0],
            objects,
        })
        .collect();
        let out = gt_frames("log", &frames, 2);
        // Frame 0: a has 2 steps (horizon), b none (missing in frame 1) -> only a.
        assert_eq!(out[0].gt.len(), 1);
        assert_eq!(out[0].gt[0].future, vec![[1.0, 0.0], [2.0, 0.0]]);
        // Frame 2: a -> [3], b -> [13, 14].
        assert_eq!(out[2].gt[0].future, vec![[3.0, 0.0]]);
        assert_eq!(out[2].gt[1].future, vec![[13.0, 0.0], [14.0, 0.0]]);
        // Frame 4 has no future at all and is dropped: frames 0..=3 remain.
        assert_eq!(
            out.iter().map(|f| f.stamp_ns).collect::<Vec<_>>(),
            vec![0, 1, 2, 3]
        );
    }
}
