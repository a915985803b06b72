"""Checks a `ppt export av2` folder with av2 itself, against the ppt dataset it came from.

Usage: av2_check.py DATASET AV2_DIR

- every AV2_DIR/ID/scenario_ID.parquet loads with
  `av2.datasets.motion_forecasting.scenario_serialization.load_argoverse_scenario_parquet`;
- each scenario has 110 timestamps 0.1 s apart, one focal track (FOCAL_TRACK, fully observed,
  its id in `focal_track_id`), scored tracks fully observed, `observed` true exactly on the first
  50 timesteps, object types and categories av2's enums;
- every position equals the dataset's state at that time to 1 mm (a state at the same stamp, or
  the point between the two states around it where the export interpolated);
- the file's Parquet schema equals the one av2's own `serialize_argoverse_scenario_parquet`
  writes for the scenario it loaded (with int64 timestamps, as av2's scenarios have them) (names, order, physical and logical types, repetition; Arrow
  `string` and pandas 3's `large_string` are the same Parquet column), and that re-serialized
  scenario loads equal to the first;
- the `log_map_archive_ID.json` beside it loads with `ArgoverseStaticMap.from_json` (skipped
  with a note where av2's map module cannot be imported, e.g. an install without its
  dependencies).

DATASET is read the way ppt reads it: every `*.parquet` under it whose path has no part starting
with `.` or `_` (a dataset folder, shard folders, or a Hive tree). Prints `OK: ...` and exits 0,
or prints every problem and exits 1. Needs av2, pandas, numpy, pyarrow
(testkit/python/requirements-av2.txt).
"""

import bisect
import dataclasses
import math
import os
import re
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from av2.datasets.motion_forecasting import scenario_serialization as ss
from av2.datasets.motion_forecasting.data_schema import ObjectType, TrackCategory

STEPS, OBSERVED, STEP_NS = 110, 50, 100_000_000
TOL_M = 1e-3


def file_safe(s):
    return re.sub(r"[^A-Za-z0-9._-]", "-", s)


def read_dataset(root):
    """{(source, log): {track_id str: sorted [(stamp_ns, x, y)]}}."""
    tracks = defaultdict(lambda: defaultdict(list))
    files = 0
    for d, dirs, names in os.walk(root):
        dirs[:] = sorted(x for x in dirs if not x.startswith((".", "_")))
        for n in sorted(names):
            if n.startswith((".", "_")) or not n.endswith(".parquet"):
                continue
            t = pq.read_table(os.path.join(d, n), columns=["source", "log", "track_id", "stamp_ns", "x", "y"])
            files += 1
            cols = {c: t.column(c).to_pylist() for c in t.column_names}
            for s, l, i, st, x, y in zip(cols["source"], cols["log"], cols["track_id"], cols["stamp_ns"], cols["x"], cols["y"]):
                if math.isfinite(x) and math.isfinite(y):
                    tracks[(s, l)][str(i)].append((st, x, y))
    for per_log in tracks.values():
        for v in per_log.values():
            v.sort()
    if files == 0:
        sys.exit(f"{root}: no Parquet table")
    return tracks


def parquet_columns(path):
    s = pq.ParquetFile(path).schema
    return [(c.name, c.physical_type, str(c.logical_type), c.max_definition_level, c.max_repetition_level) for c in s]


def arrow_types(path):
    norm = {"large_string": "string"}
    return [(f.name, norm.get(str(f.type), str(f.type))) for f in pq.read_schema(path)]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    dataset, out = Path(sys.argv[1]), Path(sys.argv[2])
    tracks = read_dataset(dataset)
    by_prefix = {}
    for key in tracks:
        by_prefix.setdefault(file_safe(f"{key[0]}_{key[1]}"), []).append(key)
    try:
        from av2.map.map_api import ArgoverseStaticMap
    except Exception as e:  # av2 installed without its map dependencies
        ArgoverseStaticMap = None
        print(f"note: av2.map.map_api not importable ({type(e).__name__}: {e}); maps not loaded")

    problems = []
    files = sorted(out.glob("*/scenario_*.parquet"))
    if not files:
        sys.exit(f"{out}: no */scenario_*.parquet")
    rows = exact = interpolated = maps = 0
    schema_checked = False
    for path in files:
        sid = path.parent.name
        where = f"{sid}:"
        if path.name != f"scenario_{sid}.parquet":
            problems.append(f"{where} file name {path.name}")
        sc = ss.load_argoverse_scenario_parquet(path)
        if sc.scenario_id != sid:
            problems.append(f"{where} scenario_id {sc.scenario_id!r}")
        ts = np.asarray(sc.timestamps_ns, dtype=np.float64)
        if len(ts) != STEPS or np.max(np.abs(np.diff(ts) - STEP_NS)) > 1e3:
            problems.append(f"{where} timestamps {len(ts)}, steps {np.unique(np.diff(ts))[:3]}")
        start = int(pq.read_table(path, columns=["start_timestamp"]).column(0)[0].as_py())
        m = re.fullmatch(r"(.*)_\d{6}(-\d+)?", sid)
        keys = by_prefix.get(m.group(1) if m else "", [])
        if len(keys) != 1:
            problems.append(f"{where} no single dataset (source, log) for its id: {keys}")
            continue
        log_tracks = tracks[keys[0]]
        focal = [t for t in sc.tracks if t.category == TrackCategory.FOCAL_TRACK]
        if len(focal) != 1 or focal[0].track_id != sc.focal_track_id:
            problems.append(f"{where} focal tracks {[t.track_id for t in focal]} vs {sc.focal_track_id!r}")
        for t in sc.tracks:
            if not isinstance(t.object_type, ObjectType) or not isinstance(t.category, TrackCategory):
                problems.append(f"{where} track {t.track_id}: {t.object_type!r} {t.category!r}")
            steps = [s.timestep for s in t.object_states]
            if t.category in (TrackCategory.FOCAL_TRACK, TrackCategory.SCORED_TRACK) and steps != list(range(STEPS)):
                problems.append(f"{where} {t.category.name} {t.track_id} has {len(steps)} steps")
            rows_t = log_tracks.get(str(t.track_id))
            if rows_t is None:
                problems.append(f"{where} track {t.track_id} not in the dataset")
                continue
            stamps = [r[0] for r in rows_t]
            for s in t.object_states:
                rows += 1
                if s.observed != (s.timestep < OBSERVED):
                    problems.append(f"{where} track {t.track_id} step {s.timestep}: observed={s.observed}")
                at = start + s.timestep * STEP_NS
                i = bisect.bisect_left(stamps, at)
                if i < len(stamps) and stamps[i] == at:
                    x, y = rows_t[i][1], rows_t[i][2]
                    exact += 1
                elif 0 < i < len(stamps):
                    (ta, xa, ya), (tb, xb, yb) = rows_t[i - 1], rows_t[i]
                    f = (at - ta) / (tb - ta)
                    x, y = xa + f * (xb - xa), ya + f * (yb - ya)
                    interpolated += 1
                else:
                    problems.append(f"{where} track {t.track_id} step {s.timestep} outside the track")
                    continue
                px, py = s.position
                if abs(px - x) > TOL_M or abs(py - y) > TOL_M:
                    problems.append(f"{where} track {t.track_id} step {s.timestep}: ({px}, {py}) vs dataset ({x}, {y})")
        if not schema_checked:
            # Once: our file against what av2's own serializer writes for the same scenario.
            with tempfile.TemporaryDirectory() as tmp:
                ref = Path(tmp) / f"scenario_{sid}.parquet"
                # The loader's timestamps are floats (np.linspace); av2's scenarios carry int64
                # nanoseconds, which the serializer writes as int64 columns.
                ints = start + np.arange(len(ts), dtype=np.int64) * STEP_NS
                ss.serialize_argoverse_scenario_parquet(ref, dataclasses.replace(sc, timestamps_ns=ints))
                if parquet_columns(ref) != parquet_columns(path):
                    problems.append(f"{where} Parquet columns {parquet_columns(path)} != av2's {parquet_columns(ref)}")
                if arrow_types(ref) != arrow_types(path):
                    problems.append(f"{where} Arrow types {arrow_types(path)} != av2's {arrow_types(ref)}")
                again = ss.load_argoverse_scenario_parquet(ref)
                if again != sc:
                    problems.append(f"{where} av2's re-serialized scenario loads differently")
            schema_checked = True
        map_path = path.parent / f"log_map_archive_{sid}.json"
        if ArgoverseStaticMap is not None:
            if not map_path.is_file():
                problems.append(f"{where} no {map_path.name}")
            else:
                ArgoverseStaticMap.from_json(map_path)
                maps += 1
    for p in problems[:50]:
        print(p)
    if problems:
        print(f"FAILED: {len(problems)} problems in {len(files)} scenarios")
        sys.exit(1)
    print(f"OK: {len(files)} scenarios loaded by av2, {rows} rows ({exact} at dataset stamps, "
          f"{interpolated} interpolated) within {TOL_M * 1e3:.0f} mm, schema as av2 writes it, "
          f"{maps} maps loaded")


if __name__ == "__main__":
    main()
