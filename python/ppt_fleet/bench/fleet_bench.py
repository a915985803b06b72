#!/usr/bin/env python3
"""Benchmark of the engine overhead of ppt-fleet: bags labeled per minute per core with Ray and
with --local, against plain `ppt run` in a shell loop, on the same bags, back to back.

    python python/ppt_fleet/bench/fleet_bench.py --ppt target/release/ppt --work /tmp/fleet_bench

Runs inside scripts/netns (re-runs itself there). Simulates --bags bags of --seconds s (once;
kept in WORK/bags), then for each repetition runs, in this order (N is --jobs, default the
machine's cores):
  loop1   for b in bags; do ppt run b ...; done                  (one at a time)
  ray1    ppt-fleet label, local Ray instance with --num-cpus 1
  track1  ppt track --all with RAYON_NUM_THREADS=1               (one bag at a time)
  loopN   the same loop through xargs -P N                        (N at a time)
  localN  ppt-fleet label --local --workers N
  rayN    ppt-fleet label, local Ray instance with --num-cpus N
  trackN  ppt track --all (its rayon pool: N threads)
`ppt track --all` is the issue's reference, but does less per bag than `ppt run` (detections and
tracker only: no forecaster, no recorder, no dataset), so the engine's overhead is taken against
the plain loop of `ppt run` at the same concurrency, and `ppt track` is reported beside it.
Checks that every labeling mode gave the same rows. Prints each run and a table of medians: wall
seconds (of the whole command, Ray's start-up included; and the fleet job's run_s, without it),
bags/min, bags/min/core (bags/min / N for the N-at-a-time modes; a lone `ppt run` is several
threads, so the 1-at-a-time modes have no per-core figure), and the overhead against loop1 or
loopN. Writes every run and the table to WORK/results.json.
"""

from __future__ import annotations

import argparse
import datetime
import glob
import json
import os
import secrets
import shutil
import socket
import statistics
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
PKG_SRC = os.path.join(REPO, "python", "ppt_fleet", "src")
ARGS = ["--detector", "pointrcnn_kitti", "--model", "cv"]


def in_netns() -> bool:
    return [n for _, n in socket.if_nameindex()] == ["lo"]


def rows_of(folder: str) -> int:
    n = 0
    for m in glob.glob(os.path.join(folder, "**", "manifest.json"), recursive=True) + glob.glob(
            os.path.join(folder, "**", "_part-*.manifest.json"), recursive=True):
        with open(m) as f:
            n += json.load(f)["rows"]
    return n


def timed(cmd, env, shell=False) -> float:
    t = time.monotonic()
    p = subprocess.run(cmd, env=env, shell=shell, capture_output=True, text=True)
    dt = time.monotonic() - t
    if p.returncode != 0:
        raise SystemExit(f"{cmd} failed ({p.returncode}):\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    return dt


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ppt", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--bags", type=int, default=16)
    ap.add_argument("--seconds", type=int, default=60)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2,
                    help="concurrency of the N-at-a-time modes (default: the cores)")
    ap.add_argument("--modes", default=None,
                    help="comma-separated subset of the modes (default: all of loop1,ray1,track1,"
                    "loopN,localN,rayN,trackN with N = --jobs), run in this order each repetition")
    ap.add_argument("--python", default=sys.executable)
    a = ap.parse_args()
    if not in_netns():
        return subprocess.call([os.path.join(REPO, "scripts", "netns"), a.python, os.path.abspath(__file__), *sys.argv[1:]])
    ppt = os.path.abspath(a.ppt)
    work = os.path.abspath(a.work)
    # A token for the jobs' local Ray instances (Ray 2.61 would otherwise create ~/.ray/auth_token).
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", NO_COLOR="1", RAY_AUTH_TOKEN=secrets.token_hex(32))
    env["PYTHONPATH"] = PKG_SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    bags_dir = os.path.join(work, "bags")
    bags = [os.path.join(bags_dir, f"urban_{i:03d}") for i in range(a.bags)]
    # The bags are kept between runs of the bench; other ones (another --bags or --seconds) are
    # not reused: the modes that glob WORK/bags/* would see them.
    spec_path = os.path.join(bags_dir, ".spec.json")
    spec = {"seconds": a.seconds, "bags": a.bags, "scenario": "urban"}
    try:
        with open(spec_path) as f:
            same = json.load(f) == spec
    except (OSError, ValueError):
        same = False
    if not same:
        shutil.rmtree(bags_dir, ignore_errors=True)
    os.makedirs(bags_dir, exist_ok=True)
    for i, b in enumerate(bags):
        if not os.path.exists(os.path.join(b, "metadata.yaml")):
            shutil.rmtree(b, ignore_errors=True)
            subprocess.run([ppt, "sim", "--scenario", "urban", "--seconds", str(a.seconds), "--seed", str(1000 + i),
                            "--out", b], check=True, capture_output=True)
    with open(spec_path, "w") as f:
        json.dump(spec, f)
    print(f"{a.bags} bags of {a.seconds} s (urban), ppt run {' '.join(ARGS)}; {os.cpu_count()} cores", flush=True)
    q = " ".join(f"'{x}'" for x in ARGS)
    fleet = [a.python, "-m", "ppt_fleet", "label", os.path.join(bags_dir, "*"), "--ppt", ppt,
             "--source", "pointrcnn=" + " ".join(ARGS), "--quiet"]

    def mode_loop(out, jobs):
        os.makedirs(out)
        if jobs == 1:
            cmd = f"for b in {bags_dir}/*; do {ppt} run \"$b\" --out {out}/$(basename \"$b\") {q} >/dev/null 2>&1 || exit 1; done"
        else:
            cmd = (f"ls -d {bags_dir}/* | xargs -P {jobs} -I{{}} sh -c "
                   f"'{ppt} run {{}} --out {out}/$(basename {{}}) {' '.join(ARGS)} >/dev/null 2>&1'")
        return timed(cmd, env, shell=True), None

    def mode_fleet(out, extra):
        wall = timed(fleet + ["--dest", out, "--tmp", out + ".tmp"] + extra, env)
        with open(os.path.join(out, "_summary.json")) as f:
            s = json.load(f)
        if s["total"]["committed"] != a.bags:
            raise SystemExit(f"{out}: {s['total']['committed']} committed of {a.bags}")
        return wall, s["run_s"]

    def mode_track(out, jobs):
        tenv = dict(env, RAYON_NUM_THREADS=str(jobs))
        return timed([ppt, "track", "--all", *bags, "--out", out, "--detector", "pointrcnn_kitti"], tenv), None

    J = a.jobs
    modes = [
        ("loop1", 1, lambda o: mode_loop(o, 1)),
        ("ray1", 1, lambda o: mode_fleet(o, ["--num-cpus", "1"])),
        ("track1", 1, lambda o: mode_track(o, 1)),
        (f"loop{J}", J, lambda o: mode_loop(o, J)),
        (f"local{J}", J, lambda o: mode_fleet(o, ["--local", "--workers", str(J)])),
        (f"ray{J}", J, lambda o: mode_fleet(o, ["--num-cpus", str(J)])),
        (f"track{J}", J, lambda o: mode_track(o, J)),
    ]
    if J == 1:
        modes = modes[:3]
    chosen = a.modes.split(",") if a.modes else [m[0] for m in modes]
    unknown = set(chosen) - {m[0] for m in modes}
    if unknown:
        raise SystemExit(f"unknown modes {sorted(unknown)}")
    modes = [m for m in modes if m[0] in chosen]
    results: dict[str, list] = {m[0]: [] for m in modes}
    runs_log = []
    want_rows = None
    for rep in range(a.reps):
        for name, cores, fn in modes:
            out = os.path.join(work, f"out_{name}_{rep}")
            shutil.rmtree(out, ignore_errors=True)
            shutil.rmtree(out + ".tmp", ignore_errors=True)
            load = os.getloadavg()[0]
            wall, run_s = fn(out)
            rows = rows_of(out) if not name.startswith("track") else None
            if rows is not None:
                if want_rows is None:
                    want_rows = rows
                elif rows != want_rows:
                    raise SystemExit(f"{name}: {rows} rows, not {want_rows} as the first run")
            results[name].append((wall, run_s))
            runs_log.append({"rep": rep, "mode": name, "wall_s": round(wall, 4),
                             "run_s": None if run_s is None else round(run_s, 4), "rows": rows,
                             "load_before": round(load, 2)})
            extra = f", tasks {run_s:.2f} s" if run_s is not None else ""
            print(f"rep {rep} {name:7s} wall {wall:7.2f} s{extra}  rows {rows}  (load before {load:.2f})", flush=True)
            shutil.rmtree(out, ignore_errors=True)
            shutil.rmtree(out + ".tmp", ignore_errors=True)

    # The machine may be shared: each repetition's modes run back to back, so the overhead is
    # taken within a repetition (against the loop of the same concurrency), then its median.
    lines = [
        f"medians of {a.reps} repetition(s); {a.bags} bags of {a.seconds} s, {want_rows} rows per labeling "
        f"run; {os.cpu_count()} cores; vs loopN: median over repetitions of (mode - loopN) / loopN (wall s, or run_s), "
        f"loopN of the same repetition and concurrency: the engine's overhead for the ppt-fleet modes",
        f"{'mode':7s} {'jobs':>4s} {'wall s':>8s} {'bags/min':>9s} {'/core':>7s} {'vs loopN':>9s} "
        f"{'run_s':>8s} {'bags/min':>9s} {'/core':>7s} {'vs loopN':>9s}",
    ]
    table = []
    for name, jobs, _ in modes:
        runs = results[name]
        w = statistics.median(r[0] for r in runs)
        bpm = a.bags / w * 60
        per_core = bpm / jobs if jobs > 1 else None
        row = {"mode": name, "jobs": jobs, "wall_s": round(w, 3), "bags_per_min": round(bpm, 2),
               "bags_per_min_per_core": None if per_core is None else round(per_core, 2)}
        line = f"{name:7s} {jobs:4d} {w:8.2f} {bpm:9.1f} " + (f"{per_core:7.1f}" if per_core is not None else f"{'-':>7s}")
        base = results.get(f"loop{jobs}")
        if base and not name.startswith("loop"):
            ov = statistics.median((r[0] - b[0]) / b[0] * 100 for r, b in zip(runs, base))
            row["overhead_pct"] = round(ov, 2)
            line += f" {ov:8.1f}%"
        else:
            line += f" {'-':>9s}"
        if runs[0][1] is not None:
            t = statistics.median(r[1] for r in runs)
            tb = a.bags / t * 60
            line += f" {t:8.2f} {tb:9.1f} " + (f"{tb / jobs:7.1f}" if jobs > 1 else f"{'-':>7s}")
            row.update(run_s=round(t, 3), run_bags_per_min=round(tb, 2))
            if base:
                ovr = statistics.median((r[1] - b[0]) / b[0] * 100 for r, b in zip(runs, base))
                row["run_overhead_pct"] = round(ovr, 2)
                line += f" {ovr:8.1f}%"
        table.append(row)
        lines.append(line)
    lines.append("loopN: plain ppt run, N at a time; run_s: the fleet job without the engine's start-up "
                 "(its summary's run_s); trackN: ppt track --all, detections and tracker only (no "
                 "forecaster, no dataset), N rayon threads.")
    print("\n" + "\n".join(lines))
    with open(os.path.join(work, "results.json"), "w") as f:
        json.dump({"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                   "argv": sys.argv[1:], "bags": a.bags, "seconds": a.seconds, "reps": a.reps, "jobs": J,
                   "cores": os.cpu_count(), "ppt_args": ARGS, "rows": want_rows, "runs": runs_log,
                   "table": table, "text": lines}, f, indent=2)
        f.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
