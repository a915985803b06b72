"""Bags to label and their log names.

A bag is given as a path (a rosbag2 folder, or an .mcap file), a glob of them, or `@FILE`: a
file listing paths or globs, one a line (`#` starts a comment). A glob that matches nothing is a
usage error (a typo must not run a job over fewer bags than meant); a listed path that does not
exist is kept, and fails as its task, with that message. A URI (`s3://...`) is kept as given and
fails as its task (not retried): this version reads bags from file systems only.

The log name of a bag is its folder name (an .mcap file's stem), with every character outside
`[A-Za-z0-9_.-]` replaced by `_`. When two different bags would get the same name, in this job or
against the commit records already in the dataset, the first one (the one with a commit record, else
the first in the order given) keeps it and the others get `NAME-XXXXXXXX`, the first 8 hex digits of the sha256 of
their absolute real path: stable across reruns, whatever else is in the job.
"""

from __future__ import annotations

import glob
import hashlib
import os
import re
from dataclasses import dataclass

UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
GLOB_CHARS = set("*?[")


class BagError(ValueError):
    pass


@dataclass(frozen=True)
class Bag:
    path: str  # absolute real path (as given if it does not exist)
    log: str


def _expand_one(spec: str, out: list[str], origin: str) -> None:
    if "://" in spec:
        if GLOB_CHARS & set(spec):
            raise BagError(f"{origin}{spec!r}: globs of URIs are not supported; list the bags")
        out.append(spec)  # kept as given: its task reports that the scheme is not supported
        return
    if GLOB_CHARS & set(spec):
        hits = sorted(glob.glob(spec, recursive=True))
        if not hits:
            raise BagError(f"{origin}{spec!r} matches no bag")
        out += hits
    else:
        out.append(spec)


def expand(specs: list[str]) -> list[str]:
    """Paths from paths, globs and @FILE lists, in order, duplicates (same real path) removed."""
    paths: list[str] = []
    for spec in specs:
        if spec.startswith("@"):
            listing = spec[1:]
            try:
                with open(listing) as f:
                    lines = f.read().splitlines()
            except OSError as e:
                raise BagError(f"bag list {listing}: {e.strerror}") from e
            base = os.path.dirname(os.path.abspath(listing))
            for n, line in enumerate(lines, 1):
                line = line.split("#", 1)[0].strip()
                if line:
                    _expand_one(line if "://" in line else os.path.join(base, line), paths, f"{listing}:{n}: ")
        else:
            _expand_one(spec, paths, "")
    seen = set()
    out = []
    for p in paths:
        real = p if "://" in p else os.path.realpath(p)
        if real not in seen:
            seen.add(real)
            out.append(real)
    if not out:
        raise BagError("no bag given")
    return out


def base_name(path: str) -> str:
    name = os.path.basename(path.rstrip("/"))
    if name.endswith(".mcap") and not os.path.isdir(path):
        name = name[: -len(".mcap")]
    name = UNSAFE.sub("_", name)
    if not name or name.startswith((".", "_")):
        name = "log" + name
    return name


def path_hash(path: str) -> str:
    return hashlib.sha256(path.encode()).hexdigest()[:8]


def assign_logs(paths: list[str], claimed: dict[str, str]) -> list[Bag]:
    """Log names for `paths`; `claimed` maps log names already committed to their bag path."""
    taken = dict(claimed)
    # Bags that already own a name in the dataset keep it.
    owner = {p: log for log, p in claimed.items()}
    bags = []
    for p in paths:
        if p in owner:
            bags.append(Bag(p, owner[p]))
            continue
        name = base_name(p)
        if name in taken and taken[name] != p:
            name = f"{name}-{path_hash(p)}"
        taken[name] = p
        bags.append(Bag(p, name))
    return bags
