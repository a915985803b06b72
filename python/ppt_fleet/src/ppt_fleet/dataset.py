"""Reading a ppt-fleet dataset: the committed parts only.

pyarrow.dataset, DuckDB and Polars read every part they find. A partition appears whole (its
staging folder is renamed into place), but it appears a moment before its commit record, and a
job killed between the two leaves a whole partition without a record until the next run redoes
it. A reader that must see committed (bag, source) pairs only lists the parts from the commit
records::

    import pyarrow.dataset as pads
    from ppt_fleet.dataset import committed_parts

    ds = pads.dataset(committed_parts(DEST), format="parquet", partitioning="hive",
                      partition_base_dir=DEST)

Needs only the standard library.
"""

from __future__ import annotations

import json
import os

from .store import COMMITS, partition


def commit_records(dest: str) -> list[dict]:
    """Every readable commit record of the dataset at `dest`, sorted by (source, log)."""
    top = os.path.join(dest, COMMITS)
    out = []
    if not os.path.isdir(top):
        return out
    for source in sorted(os.listdir(top)):
        sd = os.path.join(top, source)
        if source.startswith(".") or not os.path.isdir(sd):
            continue
        for name in sorted(os.listdir(sd)):
            if name.startswith(".") or not name.endswith(".json"):
                continue
            try:
                with open(os.path.join(sd, name)) as f:
                    out.append(json.load(f))
            except (OSError, ValueError):
                continue
    return out


def committed_parts(dest: str) -> list[str]:
    """Paths of the Parquet parts of every committed (bag, source) of the dataset at `dest`."""
    dest = os.path.abspath(dest)
    paths = []
    for rec in commit_records(dest):
        d = os.path.join(dest, partition(rec["source"], rec["log"]))
        paths += [os.path.join(d, p["name"]) for p in rec.get("parts", [])]
    return paths
