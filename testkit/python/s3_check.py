#!/usr/bin/env python3
"""End-to-end check of datasets on object storage (issue #17 part 2) against a local
S3-compatible server (moto's server mode, on 127.0.0.1).

    python testkit/python/s3_check.py --ppt target/release/ppt --work DIR

needs boto3, moto[server], pyarrow and polars (testkit/python/requirements-fleet.txt) in the
python that runs it. Re-runs itself inside scripts/netns (loopback only) unless it already is in
one, then:
  1. starts `moto.server` on 127.0.0.1 and creates a bucket; simulates 3 short bags with
     `ppt sim` and uploads 2 of them to s3://ppt-check/logs/ (the third stays local);
  2. runs `python -m ppt_fleet label` on the two s3:// bags, the local one and an s3:// bag that
     does not exist, with --dest s3://ppt-check/ds: 3 committed, the missing one failed with
     "bag not found" (exit 1); a rerun commits nothing and skips 3;
  3. checks every part against its commit record (sha256, rows), and the parts of each s3:// bag
     byte-identical to `ppt run` on a local copy of it;
  4. reads the dataset back from s3:// with pyarrow.dataset (hive partitioning) and Polars, and
     with `ppt dataset info s3://ppt-check/ds`: the same rows, the same columns, and the rows'
     source equal to the partition's; DuckDB too, with its httpfs extension from the
     duckdb-extension-httpfs package (DuckDB otherwise downloads it on first use, which the
     namespace cannot: then reported, not failed);
  5. trains one epoch with `ppt train --data s3://ppt-check/ds` (streamed from the bucket);
  6. without AWS credentials, `ppt dataset info s3://...` and `ppt-fleet label --dest s3://...`
     fail at once, saying which variable is missing.
Exits non-zero, with what failed, on any failed check.
"""

from __future__ import annotations

import argparse
import glob
import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PKG_SRC = os.path.join(REPO, "python", "ppt_fleet", "src")
BUCKET = "ppt-check"
SOURCE = "good"
SOURCE_ARGS = "--detector lidar_good --model cv"
FAILURES: list[str] = []
T0 = time.monotonic()


def say(msg: str) -> None:
    print(f"[s3_check {time.monotonic() - T0:6.1f}s] {msg}", flush=True)


def check(cond: bool, msg: str) -> bool:
    say(("ok: " if cond else "FAILED: ") + msg)
    if not cond:
        FAILURES.append(msg)
    return cond


def fatal(msg: str) -> None:
    say(f"FAILED: {msg}")
    raise SystemExit(1)


def run(cmd, env=None, timeout=300, check_rc=True):
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if check_rc and p.returncode != 0:
        fatal(f"{' '.join(cmd)} exited with {p.returncode}:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return p


def in_netns() -> bool:
    return [n for _, n in socket.if_nameindex()] == ["lo"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sha256_bytes(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def duckdb_rows(endpoint: str):
    """Rows DuckDB reads from the dataset over s3://, or why it could not: its httpfs extension
    is downloaded from the internet on first use, which the namespace does not reach, unless the
    duckdb-extension-httpfs package (PyPI) is installed beside duckdb."""
    try:
        import duckdb
    except ImportError:
        return "duckdb is not installed"
    con = duckdb.connect()
    try:
        con.execute("LOAD httpfs")
    except Exception:
        try:
            import duckdb_extension_httpfs as ext

            path = os.path.join(os.path.dirname(ext.__file__), "extensions", f"v{duckdb.__version__}",
                                "httpfs.duckdb_extension")
            con.execute(f"LOAD '{path}'")
        except Exception as e:
            return f"its httpfs extension does not load here: {str(e).splitlines()[0][:120]}"
    host = endpoint.split("://", 1)[1]
    con.execute(f"CREATE SECRET (TYPE s3, KEY_ID 'check', SECRET 'check', REGION 'us-east-1', "
                f"ENDPOINT '{host}', URL_STYLE 'path', USE_SSL false)")
    q = f"SELECT count(*) FROM read_parquet('s3://{BUCKET}/ds/source=*/log=*/*.parquet', hive_partitioning=true)"
    return int(con.execute(q).fetchone()[0])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ppt", required=True, help="the ppt binary")
    ap.add_argument("--work", required=True, help="scratch folder (emptied first)")
    ap.add_argument("--python", default=sys.executable, help="python with boto3, moto, pyarrow, polars")
    a = ap.parse_args()
    ppt = os.path.abspath(a.ppt)
    if not in_netns():
        say("re-running inside scripts/netns (loopback only)")
        return subprocess.call([os.path.join(REPO, "scripts", "netns"), a.python,
                                os.path.abspath(__file__), *sys.argv[1:]])
    work = os.path.abspath(a.work)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)

    port = free_port()
    endpoint = f"http://127.0.0.1:{port}"
    env = {k: v for k, v in os.environ.items() if not k.startswith("AWS_")}
    env.update(AWS_ACCESS_KEY_ID="check", AWS_SECRET_ACCESS_KEY="check", AWS_REGION="us-east-1",
               AWS_ENDPOINT_URL=endpoint, AWS_ALLOW_HTTP="true", NO_COLOR="1")
    env["PYTHONPATH"] = PKG_SRC + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    moto_log = open(os.path.join(work, "moto.log"), "w")
    moto = subprocess.Popen([a.python, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
                            stdout=moto_log, stderr=subprocess.STDOUT, env=env)
    try:
        for _ in range(200):
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        else:
            fatal("moto.server did not start")
        return checks(a, ppt, work, env)
    finally:
        moto.terminate()
        moto.wait(timeout=30)


def checks(a, ppt: str, work: str, env: dict) -> int:
    import boto3
    import pyarrow.dataset as pads
    import pyarrow.fs as pafs

    for k, v in env.items():
        if k.startswith("AWS_"):
            os.environ[k] = v
    s3c = boto3.client("s3", endpoint_url=env["AWS_ENDPOINT_URL"])
    s3c.create_bucket(Bucket=BUCKET)
    fs = pafs.S3FileSystem(access_key="check", secret_key="check", region="us-east-1",
                           endpoint_override=env["AWS_ENDPOINT_URL"][len("http://"):], scheme="http")
    say(f"moto.server at {env['AWS_ENDPOINT_URL']}, bucket {BUCKET}")

    # 1. bags
    bags = {}
    for i, scen in enumerate(["urban", "intersection", "highway"]):
        out = os.path.join(work, "bags", f"{scen}_{i:02d}")
        run([ppt, "sim", "--scenario", scen, "--seconds", "8", "--seed", str(200 + i), "--out", out])
        bags[os.path.basename(out)] = out
    names = sorted(bags)
    remote = names[:2]
    for n in remote:
        for f in sorted(os.listdir(bags[n])):
            s3c.upload_file(os.path.join(bags[n], f), BUCKET, f"logs/{n}/{f}")
    say(f"simulated {names}; uploaded {remote} to s3://{BUCKET}/logs/")

    # 2. the job
    dest = f"s3://{BUCKET}/ds"
    job = [a.python, "-m", "ppt_fleet", "label", *[f"s3://{BUCKET}/logs/{n}" for n in remote],
           bags[names[2]], f"s3://{BUCKET}/logs/missing", "--dest", dest,
           "--source", f"{SOURCE}={SOURCE_ARGS}", "--ppt", ppt, "--local", "--workers", "2",
           "--retries", "1", "--quiet"]
    p = run(job, env=env, check_rc=False)
    say(f"job: exit {p.returncode}\n{p.stdout}")
    summ = json.loads(fs.open_input_stream(f"{BUCKET}/ds/_summary.json").read())
    fails = summ.get("failures", [])
    check(p.returncode == 1 and summ["total"]["committed"] == 3 and len(fails) == 1
          and fails[0]["log"] == "missing" and "bag not found" in fails[0]["error"],
          f"3 committed, the missing s3:// bag failed with 'bag not found' (exit {p.returncode}, "
          f"total {summ.get('total')}, failures {[(f['log'], f['error'][:80]) for f in fails]})")
    p2 = run(job, env=env, check_rc=False)
    summ2 = json.loads(fs.open_input_stream(f"{BUCKET}/ds/_summary.json").read())
    check(summ2["total"]["committed"] == 0 and summ2["total"]["skipped"] == 3,
          f"a rerun commits nothing and skips 3 (total {summ2.get('total')})")

    # 3. parts against their commit records, and against ppt run on a local copy
    rows_total = 0
    for log in names:
        rec = json.loads(fs.open_input_stream(f"{BUCKET}/ds/_commits/{SOURCE}/{log}.json").read())
        rows_total += rec["rows"]
        for part in rec["parts"]:
            data = fs.open_input_stream(f"{BUCKET}/ds/source={SOURCE}/log={log}/{part['name']}").read()
            check(sha256_bytes(data) == part["sha256"], f"{log}/{part['name']}: sha256 as its commit record")
        if log in remote:
            solo = os.path.join(work, "solo", log)
            params = os.path.join(work, "params.yaml")
            with open(params, "w") as f:
                f.write(f"recorder:\n  ros__parameters:\n    source: {json.dumps(SOURCE)}\n")
            run([ppt, "run", bags[log], "--out", solo, *SOURCE_ARGS.split(), "--params-file", params])
            shards = sorted(glob.glob(os.path.join(solo, "dataset", f"source={SOURCE}", f"log={log}", "part-*.parquet")))
            same = len(shards) == len(rec["parts"]) and all(
                open(sd, "rb").read()
                == fs.open_input_stream(f"{BUCKET}/ds/source={SOURCE}/log={log}/{pt['name']}").read()
                for sd, pt in zip(shards, rec["parts"]))
            check(same, f"{log} (an s3:// bag): parts byte-identical to ppt run on a local copy")

    # 4. engines and ppt dataset info
    ds = pads.dataset(f"{BUCKET}/ds", filesystem=fs, format="parquet", partitioning="hive")
    t = ds.to_table()
    check(t.num_rows == rows_total, f"pyarrow.dataset from s3://: {t.num_rows} rows (commit records: {rows_total})")
    info = run([ppt, "dataset", "info", dest], env=env).stdout
    line = {l.split(":", 1)[0]: l.split(":", 1)[1].strip() for l in info.splitlines() if ":" in l}
    n_parts = len(ds.files)
    check(line.get("rows") == str(rows_total) and line.get("logs") == "3"
          and line.get("tables", "").startswith(f"{n_parts} (0 dataset folders, {n_parts} parts"),
          f"ppt dataset info {dest}: rows {line.get('rows')}, logs {line.get('logs')}, tables {line.get('tables')}")
    cols = [c.strip() for c in line.get("columns", "").split(",")]
    file_cols = [c for c in t.schema.names]
    check(cols == file_cols[: len(cols)], f"ppt's columns {cols} are the files' {file_cols[:len(cols)]}")
    check(f"source {SOURCE}: {rows_total} rows" in info, "every row's source is the partition's")
    try:
        import polars as pl

        pdf = pl.scan_parquet(f"s3://{BUCKET}/ds/source=*/log=*/*.parquet", hive_partitioning=True,
                              storage_options={"aws_access_key_id": "check", "aws_secret_access_key": "check",
                                               "aws_region": "us-east-1", "aws_endpoint_url": env["AWS_ENDPOINT_URL"],
                                               "aws_allow_http": "true"}).collect()
        check(pdf.height == rows_total, f"Polars from s3://: {pdf.height} rows")
    except ImportError:
        say("Polars not installed: skipped")
    duck = duckdb_rows(env["AWS_ENDPOINT_URL"])
    if isinstance(duck, int):
        check(duck == rows_total, f"DuckDB (httpfs) from s3://: {duck} rows")
    else:
        say(f"DuckDB: not checked from s3:// ({duck})")

    # 5. training streamed from the bucket
    model = os.path.join(work, "model")
    p = run([ppt, "train", "--data", dest, "--out", model, "--epochs", "1", "--stride", "10"], env=env, timeout=600)
    check(os.path.isfile(os.path.join(model, "model.safetensors")) and "3 tables in 3 groups" in p.stderr,
          f"ppt train --data {dest}: one epoch streamed from the bucket ({p.stderr.strip().splitlines()[0][:160]})")

    # 6. no credentials
    bare = {k: v for k, v in env.items() if not k.startswith("AWS_")}
    p = run([ppt, "dataset", "info", dest], env=bare, check_rc=False)
    check(p.returncode != 0 and "missing credentials" in p.stderr and "AWS_ACCESS_KEY_ID" in p.stderr,
          f"ppt dataset info without credentials: {p.stderr.strip()[-160:]!r}")
    p = run(job, env=bare, check_rc=False)
    check(p.returncode == 2 and "missing credentials" in p.stderr,
          f"ppt-fleet --dest s3:// without credentials: exit {p.returncode}, {p.stderr.strip()[-160:]!r}")

    say(f"{len(FAILURES)} failed check(s)" if FAILURES else "all checks passed")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
