"""Checks a `ppt export scenarionet` folder with MetaDrive, against the ppt dataset it came from.

Usage: scenarionet_check.py DATASET SN_DIR

UniTraj reads ScenarioNet datasets through ScenarioNet's `read_dataset_summary` and
`read_scenario`, which load `dataset_summary.pkl`, `dataset_mapping.pkl` and each
`mapping[name]/name` with pickle into MetaDrive's `ScenarioDescription`. Neither UniTraj nor
ScenarioNet is on PyPI; MetaDrive (`metadrive-simulator`) is, and defines the format. So this:

- reads the dataset as those two functions do (the same pickle loads, reimplemented here);
- runs `ScenarioDescription.sanity_check(check_self_type=True, valid_check=True)` on every
  scenario, and `ScenarioDescription.update_summaries` (object and number summaries, as
  ScenarioNet's converters compute them) and `get_sdc_track`;
- checks what UniTraj's preprocessing indexes: `metadata.sdc_id` and every
  `tracks_to_predict` id among the tracks, `track_index` their position in `tracks`,
  `current_time_index` 49, `ts` 110 steps 0.1 s apart, every state array 110 rows;
- checks every valid position (x, y) against the dataset's state at that time to 1 mm (equal
  stamp, or on the segment between the two states around it).

Prints `OK: ...` and exits 0, or prints the problems and exits 1. Needs metadrive-simulator,
numpy, pyarrow (testkit/python/requirements-scenarionet.txt).
"""

import bisect
import math
import os
import pickle
import sys
from collections import defaultdict

import numpy as np
import pyarrow.parquet as pq

from metadrive.scenario.scenario_description import ScenarioDescription as SD

STEPS, CURRENT, STEP_NS, TOL_M = 110, 49, 100_000_000, 1e-3


def read_dataset(root):
    """{"source/log": {track_id str: sorted [(stamp_ns, x, y)]}}, as ppt reads a dataset."""
    tracks = defaultdict(lambda: defaultdict(list))
    for d, dirs, names in os.walk(root):
        dirs[:] = sorted(x for x in dirs if not x.startswith((".", "_")))
        for n in sorted(names):
            if n.startswith((".", "_")) or not n.endswith(".parquet"):
                continue
            t = pq.read_table(os.path.join(d, n), columns=["source", "log", "track_id", "stamp_ns", "x", "y"])
            c = {k: t.column(k).to_pylist() for k in t.column_names}
            for s, l, i, st, x, y in zip(c["source"], c["log"], c["track_id"], c["stamp_ns"], c["x"], c["y"]):
                if math.isfinite(x) and math.isfinite(y):
                    tracks[f"{s}/{l}"][str(i)].append((st, x, y))
    for per_log in tracks.values():
        for v in per_log.values():
            v.sort()
    return tracks


def read_dataset_summary(path):
    """ScenarioNet's read_dataset_summary: (summary, file names, mapping)."""
    with open(os.path.join(path, SD.DATASET.SUMMARY_FILE), "rb") as f:
        summary = pickle.load(f)
    with open(os.path.join(path, SD.DATASET.MAPPING_FILE), "rb") as f:
        mapping = pickle.load(f)
    return summary, list(summary.keys()), mapping


def read_scenario(path, mapping, name):
    """ScenarioNet's read_scenario."""
    with open(os.path.join(path, mapping[name], name), "rb") as f:
        return SD(pickle.load(f))


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    dataset, out = sys.argv[1], sys.argv[2]
    tracks = read_dataset(dataset)
    summary, names, mapping = read_dataset_summary(out)
    on_disk = sorted(n for n in os.listdir(out) if SD.is_scenario_file(n))
    problems = []
    if sorted(names) != on_disk:
        problems.append(f"summary lists {len(names)} files, the folder has {len(on_disk)}")
    rows = exact = interpolated = 0
    for name in names:
        sd = read_scenario(out, mapping, name)
        where = f"{name}:"
        try:
            SD.sanity_check(dict(sd), check_self_type=True, valid_check=True)
        except AssertionError as e:
            problems.append(f"{where} sanity_check: {e}")
            continue
        md = sd[SD.METADATA]
        if summary[name].get("scenario_id") != md.get("scenario_id"):
            problems.append(f"{where} summary entry differs from the scenario's metadata")
        if sd[SD.LENGTH] != STEPS or md["current_time_index"] != CURRENT:
            problems.append(f"{where} length {sd[SD.LENGTH]}, current_time_index {md['current_time_index']}")
        if np.max(np.abs(np.diff(md[SD.TIMESTEP]) - 0.1)) > 1e-9:
            problems.append(f"{where} ts not 0.1 s apart")
        ids = list(sd[SD.TRACKS].keys())
        if md[SD.SDC_ID] not in ids:
            problems.append(f"{where} sdc_id {md[SD.SDC_ID]} not a track")
        for tid, info in md["tracks_to_predict"].items():
            if tid not in ids or ids.index(tid) != info["track_index"]:
                problems.append(f"{where} tracks_to_predict {tid}: {info}")
        sd.get_sdc_track()
        SD.update_summaries(sd)
        if md[SD.SUMMARY.NUMBER_SUMMARY][SD.SUMMARY.NUM_OBJECTS] != len(ids):
            problems.append(f"{where} number summary {md[SD.SUMMARY.NUMBER_SUMMARY]}")
        log = tracks.get(md["source_file"])
        if log is None:
            problems.append(f"{where} source_file {md['source_file']!r} not in the dataset")
            continue
        start = md["start_timestamp_ns"]
        for tid, tr in sd[SD.TRACKS].items():
            st = tr[SD.STATE]
            if any(len(v) != STEPS for v in st.values()):
                problems.append(f"{where} track {tid}: arrays of {[len(v) for v in st.values()]} rows")
            data = log.get(tid)
            if data is None:
                problems.append(f"{where} track {tid} not in the dataset")
                continue
            stamps = [r[0] for r in data]
            for k in np.flatnonzero(st["valid"]):
                rows += 1
                at = start + int(k) * STEP_NS
                i = bisect.bisect_left(stamps, at)
                if i < len(stamps) and stamps[i] == at:
                    x, y = data[i][1], data[i][2]
                    exact += 1
                elif 0 < i < len(stamps):
                    (ta, xa, ya), (tb, xb, yb) = data[i - 1], data[i]
                    f = (at - ta) / (tb - ta)
                    x, y = xa + f * (xb - xa), ya + f * (yb - ya)
                    interpolated += 1
                else:
                    problems.append(f"{where} track {tid} step {k} outside the track")
                    continue
                px, py = st["position"][k][:2]
                if abs(px - x) > TOL_M or abs(py - y) > TOL_M:
                    problems.append(f"{where} track {tid} step {k}: ({px}, {py}) vs dataset ({x}, {y})")
    for p in problems[:50]:
        print(p)
    if problems:
        print(f"FAILED: {len(problems)} problems in {len(names)} scenarios")
        sys.exit(1)
    print(f"OK: {len(names)} ScenarioNet scenarios pass MetaDrive's sanity_check (valid_check), "
          f"{rows} valid rows ({exact} at dataset stamps, {interpolated} interpolated) within "
          f"{TOL_M * 1e3:.0f} mm")


if __name__ == "__main__":
    main()
