"""Runs av2's end-to-end forecasting evaluation on a JSON input written by
cli/tests/experiments_av2.rs and prints every number as JSON on stdout.

Usage: av2_forecasting.py INPUT.json

Input: {"top_k": K, "max_range_m": R,
        "logs": {log: [{"stamp_ns", "ego": [x, y], "objects": [{"track_id", "category", "xy"}]}]},
        "predictions": {log: {stamp: [{"category", "current", "modes", "mode_scores", "score"}]}}}

Output: {"results": av2 `evaluate` output (rounded, NaN as null),
         "raw": [[category, profile, threshold, ap, ade, fde], ...] unrounded from `accumulate`}
"""

import json
import math
import sys

import numpy as np

from av2.evaluation.forecasting import eval as fe


def nan_to_none(x):
    if isinstance(x, dict):
        return {k: nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [nan_to_none(v) for v in x]
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return None if math.isnan(x) else x
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def raw_ground_truth(logs):
    """The unified label format: per log, a list of frames of numpy arrays."""
    sequences = {}
    for log, frames in logs.items():
        out = []
        for f in frames:
            n = len(f["objects"])
            xyz = np.array([[o["xy"][0], o["xy"][1], 0.0] for o in f["objects"]]).reshape(n, 3)
            out.append(
                {
                    "timestamp_ns": int(f["stamp_ns"]),
                    "translation_m": xyz,
                    "track_id": np.array([o["track_id"] for o in f["objects"]], dtype=object),
                    "name": np.array([o["category"] for o in f["objects"]], dtype=object),
                    "ego_translation_m": np.tile(
                        np.array([f["ego"][0], f["ego"][1], 0.0]), (n, 1)
                    ),
                    "size": np.ones((n, 3)),
                    "yaw": np.zeros(n),
                    "velocity_m_per_s": np.zeros((n, 3)),
                    "label": np.zeros(n, dtype=int),
                }
            )
        sequences[log] = out
    return sequences


def forecasts(logs, predictions):
    """av2's ForecastSequences, with an (empty) entry for every labelled frame."""
    out = {}
    for log, frames in logs.items():
        by_stamp = predictions.get(log, {})
        out[log] = {}
        for f in frames:
            stamp = int(f["stamp_ns"])
            out[log][stamp] = [
                {
                    "current_translation_m": np.array(p["current"], dtype=float),
                    "detection_score": float(p["score"]),
                    "score": np.array(p["mode_scores"], dtype=float),
                    "prediction_m": np.array(p["modes"], dtype=float),
                    "name": p["category"],
                    "size": np.ones(3),
                    "yaw": 0.0,
                }
                for p in by_stamp.get(str(stamp), [])
            ]
    return out


def main():
    with open(sys.argv[1]) as fh:
        data = json.load(fh)
    raw = []
    original = fe.accumulate

    def recording(*args, **kwargs):
        result = original(*args, **kwargs)
        apf, ade, fde, category, profile, threshold = result
        raw.append([category, profile, float(threshold), apf, ade, fde])
        return result

    fe.accumulate = recording
    results = fe.evaluate(
        forecasts(data["logs"], data["predictions"]),
        raw_ground_truth(data["logs"]),
        int(data["top_k"]),
        data["max_range_m"],
        None,
    )
    json.dump(nan_to_none({"results": results, "raw": raw}), sys.stdout)


if __name__ == "__main__":
    main()
