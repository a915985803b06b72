"""`ppt-fleet label`: the driver. Plans the (bag, source) tasks, skips the committed ones, runs the
rest on Ray or a local pool with retries, prints progress and the summary."""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time

from . import __version__
from . import bags as bagmod
from . import sources as srcmod
from . import store as layout
from .summary import Summary


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ppt-fleet", description=__doc__)
    p.add_argument("--version", action="version", version=f"ppt-fleet {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    lab = sub.add_parser(
        "label",
        help="pseudo-label bags with ppt run, one task per (bag, source), into a Hive dataset",
        description="Runs `ppt run` over every (bag, source) that DEST has no commit record of, "
        "as Ray tasks (or a local process pool with --local), and commits each result into "
        "DEST/source=<source>/log=<log>/part-NNNNN.parquet. Exit status 1 when any failed.",
    )
    lab.add_argument("bags", nargs="+", metavar="BAG",
                     help="bag folders (or .mcap files), globs of them (quote them), or @FILE listing them")
    lab.add_argument("--dest", required=True, help="dataset folder, on a file system every worker mounts at the same path "
                     "or s3://BUCKET/PREFIX (credentials from the AWS environment variables)")
    lab.add_argument("--source", action="append", default=[], metavar="NAME[@TOPIC]=ARGS",
                     help="a source: its name, optionally its detection topic, and the `ppt run` "
                     "options that define it, e.g. 'good@/detections/lidar_good=--detector lidar_good --model cv'")
    lab.add_argument("--sources", action="append", default=[], metavar="FILE",
                     help="sources file (TOML, or JSON by extension): [NAME] args = [...], topic = '...'")
    lab.add_argument("--ppt", default="ppt", help="the ppt binary (default: ppt on PATH)")
    lab.add_argument("--retries", type=int, default=2, help="retries of a failed task (default 2)")
    lab.add_argument("--task-timeout", type=float, default=0,
                     help="seconds one ppt run may take before it is killed and counted failed (0: no limit)")
    lab.add_argument("--tmp", default=None, help="folder for the tasks' ppt run outputs (default: the system's)")
    eng = lab.add_argument_group("engine")
    eng.add_argument("--local", action="store_true", help="run the tasks in a local process pool, without Ray")
    eng.add_argument("--workers", type=int, default=None, help="--local: pool processes (default: the cores)")
    eng.add_argument("--address", default=None,
                     help="Ray cluster to join (auto or HOST:PORT); default: start a local Ray instance")
    eng.add_argument("--num-cpus", type=int, default=None,
                     help="CPUs of the local Ray instance (default: the cores)")
    eng.add_argument("--cpus-per-task", type=float, default=1.0, help="CPUs each task declares (default 1)")
    eng.add_argument("--node-ip-address", default=None,
                     help="IP of this node for Ray (default for a local instance: 127.0.0.1)")
    ship = eng.add_mutually_exclusive_group()
    ship.add_argument("--ship-code", dest="ship_code", action="store_true", default=None,
                      help="send this package to the workers as a Ray runtime_env py_module "
                      "(default when joining a cluster with --address)")
    ship.add_argument("--no-ship-code", dest="ship_code", action="store_false")
    lab.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def _resolve_ppt(ppt: str) -> str:
    if "/" in ppt:
        path = os.path.abspath(ppt)
        if not (os.path.isfile(path) and os.access(path, os.X_OK)):
            raise SystemExit(f"ppt-fleet: --ppt {ppt}: not an executable file")
        return path
    if shutil.which(ppt) is None:
        raise SystemExit(f"ppt-fleet: --ppt {ppt}: not found on PATH")
    return ppt  # looked up on each worker's PATH


def label(a) -> int:
    try:
        sources = srcmod.collect(a.source, a.sources)
        paths = bagmod.expand(a.bags)
    except (srcmod.SourceError, bagmod.BagError) as e:
        print(f"ppt-fleet: {e}", file=sys.stderr)
        return 2
    if a.retries < 0:
        print("ppt-fleet: --retries must be >= 0", file=sys.stderr)
        return 2
    ppt = _resolve_ppt(a.ppt)
    try:
        store = layout.open_store(a.dest)
    except layout.StoreError as e:
        print(f"ppt-fleet: {e}", file=sys.stderr)
        return 2
    dest = store.url()

    # What is committed already.
    commits = {}
    claimed = {}
    for source, log, rec in store.list_commits():
        if rec is None:
            print(f"ppt-fleet: warning: unreadable commit record {source}/{log}: redone", file=sys.stderr)
            continue
        commits[(source, log)] = rec
        claimed.setdefault(log, rec.get("bag"))
    bags = bagmod.assign_logs(paths, claimed)

    summary = Summary(sources=[s.name for s in sources], dest=dest)
    todo = []
    for bag in bags:
        for s in sources:
            rec = commits.get((s.name, bag.log))
            if rec is None:
                todo.append({
                    "bag": bag.path, "log": bag.log, "source": s.to_json(), "dest": dest,
                    "ppt": ppt, "timeout": a.task_timeout, "tmp": a.tmp, "attempt": 1,
                })
            elif list(rec.get("source_args", [])) != list(s.args) or rec.get("source_topic") != s.topic:
                summary.failed({
                    "bag": bag.path, "log": bag.log, "source": s.name, "attempt": 0,
                    "error": f"committed earlier with other ppt run options ({rec.get('source_args')}, "
                    f"topic {rec.get('source_topic')}) than now ({list(s.args)}, topic {s.topic}): give "
                    f"the new options a new source name, or delete {layout.commit_path(s.name, bag.log)} to redo it",
                })
            else:
                summary.skipped(s.name, bag.log, rec)
    specs = {(t["bag"], t["source"]["name"]): t for t in todo}
    total = len(todo)
    print(f"ppt-fleet: {len(bags)} bag(s) x {len(sources)} source(s): {total} to label, "
          f"{summary.n_skipped} already committed (skipped), dataset {dest}", file=sys.stderr)

    engine = None
    t_start = time.monotonic()
    try:
        if total:
            if a.local:
                from .engine import LocalEngine

                engine = LocalEngine(a.workers or os.cpu_count() or 1)
            else:
                from .engine import RayEngine

                ship = a.ship_code if a.ship_code is not None else bool(a.address)
                # A local instance serves this machine only: keep it on loopback.
                node_ip = a.node_ip_address or (None if a.address else "127.0.0.1")
                engine = RayEngine(a.address, a.num_cpus, a.cpus_per_task, ship, node_ip)
        summary.engine = engine.name if engine else ("local" if a.local else "ray")
        summary.address = getattr(engine, "address", None)
        summary.cpus = getattr(engine, "cpus", None)
        summary.startup_s = time.monotonic() - t_start
        t_run = time.monotonic()
        queue = list(todo)
        done = 0
        while queue or (engine and engine.pending):
            while queue and len(engine.pending) < engine.capacity():
                engine.submit(queue.pop(0))
            for res in engine.wait():
                if res["status"] == "committed":
                    done += 1
                    summary.committed(res)
                    _progress(a, f"[{done}/{total}] committed {res['source']} {res['log']} "
                                 f"rows={res['rows']} tracks={res['tracks']} parts={res['parts']} "
                                 f"{res['seconds']:.2f}s (attempt {res['attempt']})")
                    continue
                attempt = res["attempt"]
                first = res["error"].splitlines()[0] if res["error"] else ""
                if attempt <= a.retries and res.get("retry", True):
                    _progress(a, f"[{done}/{total}] retry {attempt}/{a.retries} {res['source']} {res['log']}: {first}")
                    queue.append(dict(specs[(res["bag"], res["source"])], attempt=attempt + 1))
                    summary.attempt_failed(res)
                    continue
                done += 1
                summary.failed(res)
                _progress(a, f"[{done}/{total}] FAILED {res['source']} {res['log']} after {attempt} "
                             f"attempt(s) {res['seconds']:.2f}s: {first}")
        summary.run_s = time.monotonic() - t_run
    finally:
        if engine:
            engine.close()
    summary.wall_s = time.monotonic() - t_start
    print(summary.table())
    try:
        store.put_json(summary.to_json(), layout.SUMMARY)
    except Exception as e:
        print(f"ppt-fleet: could not write {layout.SUMMARY}: {e}", file=sys.stderr)
    return 1 if summary.n_failed else 0


def _progress(a, line: str) -> None:
    if not a.quiet:
        print(line, file=sys.stderr, flush=True)


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    if a.command == "label":
        return label(a)
    return 2
