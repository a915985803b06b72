"""Pseudo-label sources: a name plus the `ppt run` arguments that define it.

On the command line::

    --source 'NAME=ARGS'          ARGS: `ppt run` options, split like a shell would
    --source 'NAME@TOPIC=ARGS'    the same, reading the detections from TOPIC instead of /detections

In a file (`--sources FILE`, TOML or JSON, chosen by the extension)::

    [lidar_good]
    topic = "/detections/lidar_good"        # optional
    args = ["--detector", "lidar_good", "--model", "cv"]

A topic is passed to `ppt run` as a generated `--params-file` that sets the detections stage's
`input_topics`, so it cannot be combined with a `--params-file` of one's own. That generated file
also sets the recorder's `source` to the source's name (the rows' `source` column is then the
name of their `source=` partition); a source with its own `--params-file` sets it there.
"""

from __future__ import annotations

import json
import os
import re
import shlex
from dataclasses import dataclass, field

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")

# ppt run options whose value is a file or folder: made absolute, so that a task running in a
# Ray worker's own working directory finds them. `--detector` and `--model` also take shipped
# names (`lidar_good`, `cv`, `default`), which are left as they are.
PATH_OPTIONS = {"--config", "--params-file"}
PATH_OR_NAME_OPTIONS = {"--detector", "--model"}
# Options the fleet owns.
FORBIDDEN = {"--out"}


class SourceError(ValueError):
    pass


@dataclass(frozen=True)
class Source:
    name: str
    args: tuple[str, ...] = field(default_factory=tuple)
    topic: str | None = None

    def to_json(self) -> dict:
        return {"name": self.name, "args": list(self.args), "topic": self.topic}


def _is_path(opt: str, val: str) -> bool:
    if opt in PATH_OPTIONS:
        return True
    if opt == "--model":  # default | cv | DIR
        return val not in ("default", "cv")
    # --detector NAME|FILE: a shipped name has no '/' and no extension
    return "/" in val or val.endswith(".toml")


def _normalise_args(name: str, args: list[str], base: str) -> tuple[str, ...]:
    out: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        opt, eq, val = a.partition("=")
        if not a.startswith("--"):
            raise SourceError(
                f"source {name}: {a!r} is not an option; a source gives `ppt run` options only "
                "(the bag is the fleet's)"
            )
        if opt in FORBIDDEN:
            raise SourceError(f"source {name}: {opt} is set by ppt-fleet, not by a source")
        if opt in PATH_OPTIONS | PATH_OR_NAME_OPTIONS:
            if not eq:
                if i + 1 >= len(args):
                    raise SourceError(f"source {name}: {opt} needs a value")
                i += 1
                val = args[i]
            path = os.path.join(base, val)
            if _is_path(opt, val):
                if not os.path.exists(path):
                    raise SourceError(f"source {name}: {opt} {val}: no such file or folder")
                val = os.path.abspath(path)
            out += [opt, val]
        else:
            out.append(a)
        i += 1
    return tuple(out)


def _make(name: str, args: list[str], topic: str | None, base: str) -> Source:
    if not NAME_RE.match(name):
        raise SourceError(
            f"source name {name!r}: use letters, digits, '_', '.', '-' (first a letter or digit): "
            "it becomes a folder name source=NAME"
        )
    if topic is not None and not topic.startswith("/"):
        raise SourceError(f"source {name}: topic {topic!r} must start with '/'")
    norm = _normalise_args(name, list(args), base)
    if topic is not None and "--params-file" in norm:
        raise SourceError(
            f"source {name}: a topic and --params-file together: set input_topics in the params "
            "file instead"
        )
    return Source(name, norm, topic)


def parse_cli(spec: str, base: str = ".") -> Source:
    """`NAME=ARGS` or `NAME@TOPIC=ARGS`."""
    head, eq, rest = spec.partition("=")
    if not eq:
        raise SourceError(f"--source {spec!r}: expected NAME=ARGS or NAME@TOPIC=ARGS")
    name, at, topic = head.partition("@")
    return _make(name, shlex.split(rest), topic if at else None, base)


def load_file(path: str) -> list[Source]:
    base = os.path.dirname(os.path.abspath(path))
    with open(path, "rb") as f:
        data = f.read()
    if path.endswith(".json"):
        table = json.loads(data)
    else:
        import tomllib

        table = tomllib.loads(data.decode())
    if not isinstance(table, dict) or not table:
        raise SourceError(f"{path}: expected a table of sources")
    out = []
    for name, body in table.items():
        if not isinstance(body, dict):
            raise SourceError(f"{path}: source {name}: expected a table with `args` (and `topic`)")
        unknown = set(body) - {"args", "topic"}
        if unknown:
            raise SourceError(f"{path}: source {name}: unknown keys {sorted(unknown)}")
        args = body.get("args", [])
        if isinstance(args, str):
            args = shlex.split(args)
        if not all(isinstance(a, str) for a in args):
            raise SourceError(f"{path}: source {name}: args must be strings")
        # Paths in a sources file are relative to the file.
        out.append(_make(name, args, body.get("topic"), base))
    return out


def collect(cli_specs: list[str], files: list[str]) -> list[Source]:
    sources: list[Source] = []
    for f in files:
        sources += load_file(f)
    sources += [parse_cli(s) for s in cli_specs]
    seen = set()
    for s in sources:
        if s.name in seen:
            raise SourceError(f"source {s.name} given twice")
        seen.add(s.name)
    if not sources:
        raise SourceError("no source: give --source NAME=ARGS or --sources FILE")
    return sources
