#!/usr/bin/env python3
"""End-to-end check of ppt_fleet (issue #17 part 1) against a real local Ray cluster.

    python testkit/python/fleet_check.py --ppt target/release/ppt --work DIR

Re-runs itself inside scripts/netns (a network namespace with loopback only) unless it already
is in one, then:
  1. simulates 12 short bags with `ppt sim` and corrupts one (its .mcap overwritten with random
     bytes, so `ppt run` refuses it);
  2. starts a Ray head (`ray start --head --node-ip-address=127.0.0.1 --num-cpus=2`) and one
     worker node (`ray start --address=...`), both on 127.0.0.1;
  3. runs `python -m ppt_fleet label` against the cluster with two sources and checks: 11 bags
     committed per source, the corrupted one reported failed with ppt's error in the summary
     (table and _summary.json), exit status 1, no parts of it visible;
  4. reruns the job after planting what a killed job leaves (a partition without its commit record
     and a staging folder, for the corrupted bag): nothing committed, 11 skipped per source, the
     leftovers removed, the dataset otherwise untouched; then, without AWS credentials, an s3://
     --dest is refused (exit 2) and an s3:// bag is a per-bag failure that says so, tried once;
  5. runs `ppt run` on every good bag alone with each source's options and checks that the rows
     and tracks of each (bag, source) equal what its parts' manifests say, and that the fleet's
     parts and manifests are byte-identical to that run's own (its dataset is the same Hive
     partition);
  6. reads the whole dataset with pyarrow.dataset (hive partitioning), and DuckDB and Polars where
     they are installed, and checks the row count, the columns and the partition values; the
     same with a staging folder planted (a partition being committed): none of them sees it;
     ppt_fleet.dataset.committed_parts lists the same parts;
stopping the cluster (`ray stop --force`) in any case. Exits non-zero, with what failed, on any
failed check.
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG_SRC = os.path.join(REPO, "python", "ppt_fleet", "src")
N_BAGS = 12
BAD = 6  # index of the corrupted bag
SECONDS = 8
SCENARIOS = ["urban", "intersection", "highway"]
# name -> (detection topic, ppt run options)
SOURCES = {
    "lidar_good_ab3dmot": ("/detections/lidar_good", ["--detector", "lidar_good", "--model", "cv"]),
    "radar_noisy_centerpoint": (
        "/detections/radar_noisy",
        ["--detector", "radar_noisy", "--config", os.path.join(REPO, "configs/tracker/centerpoint.toml"),
         "--model", "cv"],
    ),
}
FAILURES: list[str] = []
T0 = time.monotonic()


def say(msg: str) -> None:
    print(f"[fleet_check {time.monotonic() - T0:6.1f}s] {msg}", flush=True)


def check(cond: bool, msg: str, quiet: bool = False) -> bool:
    if cond:
        if not quiet:
            say(f"ok: {msg}")
    else:
        say(f"FAILED: {msg}")
        FAILURES.append(msg)
    return cond


def fatal(msg: str) -> None:
    say(f"FAILED: {msg}")
    raise SystemExit(1)


def run(cmd, env=None, timeout=300, check_rc=True, **kw):
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, **kw)
    if check_rc and p.returncode != 0:
        fatal(f"{' '.join(cmd)} exited with {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p


def in_netns() -> bool:
    return [n for _, n in socket.if_nameindex()] == ["lo"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sha256(path: str) -> str:
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def params_file(work: str, name: str, topic: str) -> str:
    """The params file ppt_fleet gives `ppt run` for this source (its topic, and its name as the
    recorder's source), written out by hand: `ppt run` alone gets the same options."""
    path = os.path.join(work, f"params_{name}.yaml")
    with open(path, "w") as f:
        f.write(f"detections:\n  ros__parameters:\n    input_topics: [{json.dumps(topic)}]\n"
                f"recorder:\n  ros__parameters:\n    source: {json.dumps(name)}\n")
    return path


def snapshot(dest: str) -> dict:
    """Every file of the dataset with its sha256 and mtime."""
    out = {}
    for p in glob.glob(os.path.join(dest, "**", "*"), recursive=True):
        if os.path.isfile(p) and not p.endswith("_summary.json"):
            st = os.stat(p)
            out[os.path.relpath(p, dest)] = (sha256(p), st.st_mtime_ns)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ppt", required=True, help="the ppt binary")
    ap.add_argument("--work", required=True, help="scratch folder (emptied first)")
    ap.add_argument("--python", default=sys.executable, help="python with ray and pyarrow")
    a = ap.parse_args()
    ppt = os.path.abspath(a.ppt)
    if not os.access(ppt, os.X_OK):
        fatal(f"--ppt {a.ppt}: not an executable")
    python = a.python

    if not in_netns():
        netns = os.path.join(REPO, "scripts", "netns")
        say("re-running inside scripts/netns (loopback only)")
        return subprocess.call([netns, python, os.path.abspath(__file__), *sys.argv[1:]])

    env = dict(os.environ)
    env["RAY_USAGE_STATS_ENABLED"] = "0"
    # Ray 2.61 refuses to start a cluster without an authentication token (token auth is on by
    # default): the head, the worker node and the job share this one, through the environment,
    # so nothing is written to ~/.ray.
    env["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    env["PYTHONPATH"] = PKG_SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    # The Ray processes must not pick up the package from PYTHONPATH: the job ships it to them
    # (runtime_env py_modules), as it would to a real cluster.
    ray_env = dict(env)
    ray_env.pop("PYTHONPATH")
    ray_bin = os.path.join(os.path.dirname(python), "ray")
    if not os.path.exists(ray_bin):
        ray_bin = shutil.which("ray") or fatal("no `ray` command beside the python or on PATH")

    work = os.path.abspath(a.work)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    bags_dir = os.path.join(work, "bags")
    dest = os.path.join(work, "dataset")
    solo = os.path.join(work, "solo")

    # 1. bags
    bags = []
    for i in range(N_BAGS):
        scen = SCENARIOS[i % len(SCENARIOS)]
        out = os.path.join(bags_dir, f"{scen}_{i:02d}")
        run([ppt, "sim", "--scenario", scen, "--seconds", str(SECONDS), "--seed", str(100 + i), "--out", out])
        bags.append(out)
    bad = bags[BAD]
    bad_log = os.path.basename(bad)
    (mcap,) = glob.glob(os.path.join(bad, "*.mcap"))
    size = os.path.getsize(mcap)
    with open(mcap, "wb") as f:
        f.write(os.urandom(size))
    with open(os.path.join(work, "bags.txt"), "w") as f:
        f.write("# the bags of the check\n" + "".join(os.path.relpath(b, work) + "\n" for b in bags))
    say(f"simulated {N_BAGS} bags of {SECONDS} s; corrupted {bad_log}")

    sources_toml = os.path.join(work, "sources.toml")
    with open(sources_toml, "w") as f:
        for name, (topic, args) in SOURCES.items():
            f.write(f"[{name}]\ntopic = {json.dumps(topic)}\nargs = {json.dumps(args)}\n\n")

    # 2. cluster
    ray_tmp = tempfile.mkdtemp(prefix="rayfc-", dir="/tmp")
    port = free_port()
    address = f"127.0.0.1:{port}"
    try:
        run([ray_bin, "start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=2",
             "--include-dashboard=false", "--disable-usage-stats", f"--temp-dir={ray_tmp}"],
            env=ray_env, timeout=120)
        run([ray_bin, "start", f"--address={address}", "--node-ip-address=127.0.0.1", "--num-cpus=2",
             "--disable-usage-stats"], env=ray_env, timeout=120)
        say(f"Ray head at {address} and one worker node")

        job = [python, "-m", "ppt_fleet", "label", "@" + os.path.join(work, "bags.txt"), "--dest", dest,
               "--sources", sources_toml, "--ppt", ppt, "--address", address,
               "--node-ip-address", "127.0.0.1", "--retries", "1", "--tmp", os.path.join(work, "tmp")]

        # 3. first run
        t = time.monotonic()
        p = run(job, env=env, timeout=600, check_rc=False)
        first_s = time.monotonic() - t
        say(f"fleet job: exit {p.returncode} in {first_s:.1f} s; its table:\n{p.stdout}")
        with open(os.path.join(work, "run1.stderr"), "w") as f:
            f.write(p.stderr)
        check(p.returncode == 1, f"first run exits 1 when a bag failed (got {p.returncode})")
        summ_path = os.path.join(dest, "_summary.json")
        if not os.path.exists(summ_path):
            fatal(f"no {summ_path}; stderr:\n{p.stderr[-4000:]}")
        with open(summ_path) as f:
            summ = json.load(f)
        check(summ.get("cpus") == 4, f"the job saw both nodes' CPUs (4; got {summ.get('cpus')})")
        for name in SOURCES:
            s = summ["sources"].get(name, {})
            check(s.get("committed") == N_BAGS - 1 and s.get("failed") == 1 and s.get("skipped") == 0,
                  f"{name}: 11 committed, 1 failed, 0 skipped (got {s.get('committed')}, {s.get('failed')}, {s.get('skipped')})")
            check(s.get("rows", 0) > 0 and s.get("tracks", 0) > 0, f"{name}: rows and tracks counted ({s.get('rows')}, {s.get('tracks')})")
        fails = summ.get("failures", [])
        check(sorted((f["source"], f["log"]) for f in fails) == sorted((n, bad_log) for n in SOURCES),
              f"the failures are the corrupted bag, once per source (got {[(f['source'], f['log']) for f in fails]})")
        for f in fails:
            check("not an MCAP file" in f["error"] or "corrupt" in f["error"],
                  f"{f['source']}: the failure carries ppt's error: {f['error'].splitlines()[0] if f['error'] else ''!r}")
            check(f["attempts"] == 2, f"{f['source']}: tried 1 + --retries 1 times (got {f['attempts']})")
        check("not an MCAP file" in p.stdout or "corrupt" in p.stdout, "the printed summary shows the error")
        progress = [l for l in p.stderr.splitlines() if l.startswith("[") and "] committed " in l]
        check(len(progress) == 2 * (N_BAGS - 1), f"one progress line per committed task (got {len(progress)})")
        check(not os.path.exists(os.path.join(dest, f"source={next(iter(SOURCES))}", f"log={bad_log}")),
              "no partition folder for the failed bag")
        tmp_left = [n for n in os.listdir(dest) if n.startswith(".")] + glob.glob(os.path.join(dest, "**", ".*"), recursive=True)
        check(not tmp_left, f"no temporary files left in the dataset ({tmp_left[:3]})")

        # 4. rerun, with a killed job's leftovers for the corrupted bag
        before = snapshot(dest)
        good_part = sorted(glob.glob(os.path.join(dest, "source=*", "log=*", "part-*.parquet")))[0]
        first_source = next(iter(SOURCES))
        planted = [os.path.join(dest, f"source={first_source}", f"log={bad_log}"),
                   os.path.join(dest, f"source={first_source}", f".log={bad_log}.staging-1-deadbeef")]
        for d in planted:
            os.makedirs(d)
            shutil.copy(good_part, os.path.join(d, "part-00000.parquet"))
        p2 = run(job, env=env, timeout=600, check_rc=False)
        with open(summ_path) as f:
            summ2 = json.load(f)
        say(f"rerun: exit {p2.returncode}; its table:\n{p2.stdout}")
        for name in SOURCES:
            s = summ2["sources"].get(name, {})
            check(s.get("committed") == 0 and s.get("skipped") == N_BAGS - 1 and s.get("failed") == 1,
                  f"rerun, {name}: 0 committed, 11 skipped, 1 failed again (got {s.get('committed')}, {s.get('skipped')}, {s.get('failed')})")
        check(not any(os.path.exists(d) for d in planted),
              "the rerun removed the uncommitted partition and the staging folder a killed job left")
        check(snapshot(dest) == before, "the rerun left every other file of the dataset as it was")
    finally:
        subprocess.run([ray_bin, "stop", "--force"], env=ray_env, capture_output=True, timeout=120)
        shutil.rmtree(ray_tmp, ignore_errors=True)
        say("ray stop --force")

    # 4b. object storage without credentials is refused clearly (s3_check.py runs it with them)
    env = {k: v for k, v in env.items() if not k.startswith("AWS_")}
    p3 = run(job[:job.index("--address")] + ["--dest", "s3://bucket/prefix", "--local"], env=env,
             timeout=120, check_rc=False)
    check(p3.returncode == 2 and "missing credentials" in p3.stderr,
          f"an s3:// --dest without credentials is refused with exit 2 and a message (got {p3.returncode}: {p3.stderr.strip()[-200:]!r})")
    s3dest = os.path.join(work, "dataset_s3bag")
    p4 = run([python, "-m", "ppt_fleet", "label", "s3://bucket/logs/drive_01", bags[0], "--dest", s3dest,
              "--source", "good=--detector lidar_good --model cv", "--ppt", ppt, "--local", "--workers", "1",
              "--retries", "2", "--quiet"], env=env, timeout=300, check_rc=False)
    try:
        with open(os.path.join(s3dest, "_summary.json")) as f:
            s3s = json.load(f)
    except OSError:
        s3s = {}
    s3f = s3s.get("failures", [])
    check(p4.returncode == 1 and s3s.get("total", {}).get("committed") == 1 and len(s3f) == 1
          and "missing credentials" in s3f[0]["error"] and s3f[0]["attempts"] == 1
          and "missing credentials" in p4.stdout,
          f"an s3:// bag without credentials fails alone, once, saying so; the other bag is committed (exit {p4.returncode}, "
          f"failures {[(f['log'], f['attempts'], f['error'][:60]) for f in s3f]})")

    # 5. each bag alone
    expected_rows = 0
    compared = 0
    fails_before = len(FAILURES)
    for name, (topic, args) in SOURCES.items():
        params = params_file(work, name, topic)
        for bag in bags:
            log = os.path.basename(bag)
            if bag == bad:
                continue
            out = os.path.join(solo, name, log)
            run([ppt, "run", bag, "--out", out, *args, "--params-file", params], timeout=300)
            # ppt run's own dataset: one partition, named as the fleet's.
            shards = sorted(glob.glob(os.path.join(out, "dataset", f"source={name}", f"log={log}", "part-*.parquet")))
            manifests = [os.path.join(os.path.dirname(p), "_" + os.path.basename(p)[:-len(".parquet")] + ".manifest.json")
                         for p in shards]
            rows = tracks = 0
            for mp in manifests:
                with open(mp) as f:
                    m = json.load(f)
                rows += m["rows"]
                tracks += m["tracks"]
            rec_path = os.path.join(dest, "_commits", name, f"{log}.json")
            if not check(os.path.exists(rec_path), f"{name}/{log}: commit record", quiet=True):
                continue
            with open(rec_path) as f:
                rec = json.load(f)
            ok = check(rec["rows"] == rows and rec["tracks"] == tracks and len(rec["parts"]) == len(shards),
                       f"{name}/{log}: {rows} rows, {tracks} tracks, {len(shards)} part(s) as ppt run alone "
                       f"(fleet: {rec['rows']}, {rec['tracks']}, {len(rec['parts'])})", quiet=True)
            if ok:
                part_dir = os.path.join(dest, f"source={name}", f"log={log}")
                for n, (sd, smd) in enumerate(zip(shards, manifests)):
                    part = os.path.join(part_dir, f"part-{n:05d}.parquet")
                    same = os.path.exists(part) and sha256(part) == sha256(sd)
                    if not same:
                        check(False, f"{name}/{log}: {os.path.basename(part)} is byte-identical to {os.path.basename(sd)} of ppt run alone")
                    man = os.path.join(part_dir, f"_part-{n:05d}.manifest.json")
                    if not (os.path.exists(man) and sha256(man) == sha256(smd)):
                        check(False, f"{name}/{log}: {os.path.basename(man)} equals {os.path.basename(smd)} of ppt run alone")
            expected_rows += rows
            compared += 1
    n_fail = len(FAILURES) - fails_before
    check(n_fail == 0 and compared == len(SOURCES) * (N_BAGS - 1),
          f"{compared} (bag, source) pairs: rows, tracks, parts and manifests as ppt run alone on the bag")
    check(expected_rows > 0, f"the good bags give {expected_rows} rows in all")

    # 6. engines
    import pyarrow.dataset as pads
    import pyarrow.parquet as pq

    first_part = sorted(glob.glob(os.path.join(dest, "source=*", "log=*", "part-*.parquet")))[0]
    file_cols = pq.read_schema(first_part).names
    want_pairs = {(n, os.path.basename(b)) for n in SOURCES for b in bags if b != bad}
    all_parts = sorted(glob.glob(os.path.join(dest, "source=*", "log=*", "part-*.parquet")))
    row_sources = {}
    for part in all_parts:
        psrc = os.path.basename(os.path.dirname(os.path.dirname(part)))[len("source="):]
        row_sources.setdefault(psrc, set()).update(pq.read_table(part, columns=["source"]).column(0).to_pylist())
    check(row_sources == {n: {n} for n in SOURCES},
          f"the rows' source column is the partition's source in every part ({ {k: sorted(v) for k, v in row_sources.items()} })")
    sys.path.insert(0, PKG_SRC)
    from ppt_fleet.dataset import committed_parts

    listed = committed_parts(dest)
    check(sorted(listed) == sorted(glob.glob(os.path.join(dest, "source=*", "log=*", "part-*.parquet"))),
          f"committed_parts lists every part of the committed pairs ({len(listed)})")
    tc = pads.dataset(listed, format="parquet", partitioning="hive", partition_base_dir=dest).to_table()
    check(tc.num_rows == expected_rows and sorted(tc.column_names) == sorted(file_cols),
          f"pyarrow.dataset over committed_parts: {tc.num_rows} rows, the parts' columns")
    read_engines(dest, expected_rows, file_cols, want_pairs, "")
    staging = os.path.join(dest, f"source={next(iter(SOURCES))}", ".log=planted.staging-1-deadbeef")
    os.makedirs(staging)
    shutil.copy(first_part, os.path.join(staging, "part-00000.parquet"))
    read_engines(dest, expected_rows, file_cols, want_pairs, " (staging folder planted: not seen)")
    shutil.rmtree(staging)

    if FAILURES:
        say(f"{len(FAILURES)} check(s) failed:\n  " + "\n  ".join(FAILURES))
        return 1
    say(f"all checks passed in {time.monotonic() - T0:.1f} s")
    return 0


def read_engines(dest: str, expected_rows: int, file_cols: list, want_pairs: set, note: str) -> None:
    import pyarrow.dataset as pads

    d = pads.dataset(dest, format="parquet", partitioning="hive")
    t = d.to_table()
    check(t.num_rows == expected_rows, f"pyarrow.dataset: {t.num_rows} rows (manifests: {expected_rows}){note}")
    check(sorted(t.column_names) == sorted(file_cols), f"pyarrow.dataset: the columns of the parts ({t.column_names})")
    pairs = set(zip(t.column("source").to_pylist(), t.column("log").to_pylist()))
    check(pairs == want_pairs, f"pyarrow.dataset: source and log values are the partitions' ({len(pairs)} pairs){note}")
    glob_pat = os.path.join(dest, "source=*", "log=*", "*.parquet")
    try:
        import duckdb
    except ImportError:
        say("skipped: DuckDB is not installed")
    else:
        con = duckdb.connect()

        def q(sql: str) -> list:
            return con.execute(sql.replace("DS", f"read_parquet('{glob_pat}', hive_partitioning=true)")).fetchall()

        n = q("select count(*) from DS")[0][0]
        cols = [c[0] for c in q("describe select * from DS")]
        dpairs = set(q("select distinct source, log from DS"))
        check(n == expected_rows, f"DuckDB: {n} rows{note}")
        check(sorted(cols) == sorted(file_cols), f"DuckDB: the same columns ({len(cols)}){note}")
        check(dpairs == want_pairs, f"DuckDB: the same source and log values{note}")
    try:
        import polars as pl
    except ImportError:
        say("skipped: Polars is not installed")
    else:
        lf = pl.scan_parquet(glob_pat, hive_partitioning=True)
        n = lf.select(pl.len()).collect().item()
        cols = lf.collect_schema().names()
        ppairs = set(lf.select("source", "log").unique().collect().iter_rows())
        check(n == expected_rows, f"Polars: {n} rows{note}")
        check(sorted(cols) == sorted(file_cols), f"Polars: the same columns ({len(cols)}){note}")
        check(ppairs == want_pairs, f"Polars: the same source and log values{note}")


if __name__ == "__main__":
    sys.exit(main())
