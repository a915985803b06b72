"""One unit of work: `ppt run` over one bag for one source, committed into the dataset.

Runs in a Ray worker or a local pool process; needs only the standard library. Never raises for a
failure of the work: it returns a result whose `status` is "failed" with the error text, so the
driver retries (unless the failure says another attempt cannot change it) and reports every
failure the same way.
"""

from __future__ import annotations

import hashlib
import glob
import json
import os
import re
import shutil
import socket
import subprocess
import tempfile
import time
import traceback

from . import store as layout

ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
ERROR_LINES = 15
_VERSIONS: dict[str, str] = {}


def _tail(text: str, n: int = ERROR_LINES) -> str:
    lines = [ANSI.sub("", l).rstrip() for l in text.splitlines()]
    lines = [l for l in lines if l]
    return "\n".join(lines[-n:])


def _ppt_version(ppt: str, env: dict) -> str:
    if ppt not in _VERSIONS:
        try:
            out = subprocess.run([ppt, "--version"], capture_output=True, text=True, env=env, timeout=60)
            _VERSIONS[ppt] = out.stdout.strip() or out.stderr.strip()
        except OSError as e:
            _VERSIONS[ppt] = f"unknown ({e})"
    return _VERSIONS[ppt]


def sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class TaskError(Exception):
    pass


def _detection_frames(stdout: str):
    """frames_in of the detections stage from `ppt run`'s report (None if not printed)."""
    for line in stdout.splitlines():
        line = line.strip()
        if line.startswith("detections ") and "busy" in line:
            m = re.search(r"\bframes_in=(\d+)", line)
            return int(m.group(1)) if m else 0
    return None


def _bag_topics(ppt: str, bag: str, env: dict) -> str:
    try:
        out = subprocess.run([ppt, "bag", "info", bag], capture_output=True, text=True, env=env, timeout=120)
    except OSError:
        return ""
    return ", ".join(re.findall(r"Topic: (\S+) \| Type: vision_msgs/msg/Detection3DArray", out.stdout)
                     + re.findall(r"Topic: (\S+) \| Type: autoware_perception_msgs/msg/DetectedObjects", out.stdout))


class NotRetryable(TaskError):
    """A failure that another attempt cannot change (the driver does not retry it)."""


def params_yaml(src: dict) -> str | None:
    """The `--params-file` the fleet gives `ppt run` for a source (None when the source has its
    own): the detections stage reads the source's topic, and the recorder's `source` is the
    source's name, so that the rows' `source` column is the name of their `source=` partition.
    Without it every source of a log would write `<detector>+<tracker name>`, and two sources
    with the same detector and tracker (two configurations of one) would give rows that ppt's
    readers, which join tracks by (source, log, track_id), take for one."""
    if "--params-file" in src["args"]:
        return None
    text = ""
    if src.get("topic"):
        text += "detections:\n  ros__parameters:\n    input_topics: [%s]\n" % json.dumps(src["topic"])
    text += "recorder:\n  ros__parameters:\n    source: %s\n" % json.dumps(src["name"])
    return text


def _run_ppt(spec: dict, work: str, env: dict) -> tuple[str, float, str | None]:
    bag = spec["bag"]
    log = spec["log"]
    src = spec["source"]
    if "://" in bag:
        from . import s3

        try:
            s3.path_of(bag)
            s3.check_credentials(bag)
        except s3.S3Error as e:
            raise NotRetryable(str(e)) from None
        # Downloaded into a folder named after the log, which ppt then names the rows after.
        try:
            local = s3.download(bag, os.path.join(work, "in", log))
        except FileNotFoundError as e:
            raise TaskError(str(e)) from None
        except OSError as e:
            raise TaskError(f"{bag}: download failed: {e}") from None
        out = os.path.join(work, "out")
        return _ppt_on(spec, work, env, local, out)
    if not os.path.exists(bag):
        raise TaskError(f"bag not found: {bag}")
    if not os.access(bag, os.R_OK):
        raise TaskError(f"bag not readable: {bag}")
    # ppt names the rows' `log` after the name of the path it is given (a folder's name, an
    # .mcap file's whole name). When the log name is not that (an .mcap file's stem, unsafe
    # characters, a name taken by another bag), run it on a link named after the log, so the
    # file's log column and the partition's agree.
    link = bag
    if os.path.basename(bag.rstrip("/")) != log:
        os.makedirs(os.path.join(work, "in"))
        link = os.path.join(work, "in", log)
        os.symlink(bag, link)
    out = os.path.join(work, "out")
    return _ppt_on(spec, work, env, link, out)


def _ppt_on(spec: dict, work: str, env: dict, link: str, out: str) -> tuple[str, float, str | None]:
    """Runs `ppt run` on the local bag `link` (the bag, a link to it, or its download)."""
    bag = spec["bag"]
    src = spec["source"]
    cmd = [spec["ppt"], "run", link, "--out", out, *src["args"]]
    params_text = params_yaml(src)
    if params_text:
        params = os.path.join(work, "params.yaml")
        with open(params, "w") as f:
            f.write(params_text)
        cmd += ["--params-file", params]
    timeout = spec.get("timeout") or None
    t0 = time.monotonic()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired as e:
        err = e.stderr.decode(errors="replace") if isinstance(e.stderr, bytes) else (e.stderr or "")
        raise TaskError(f"ppt run killed after the --task-timeout of {timeout} s\n" + _tail(err)) from None
    except OSError as e:
        raise TaskError(f"cannot start {spec['ppt']}: {e}") from None
    seconds = time.monotonic() - t0
    if p.returncode != 0:
        text = _tail(p.stderr + "\n" + p.stdout).replace(link, bag).replace(work + "/", "")
        last = text.splitlines()[-1] if text else "(no output)"
        more = "\n" + text if text.count("\n") else ""
        raise TaskError(f"ppt run exited with status {p.returncode}: {last}{more}")
    frames = _detection_frames(p.stdout)
    if frames == 0:
        topic = src.get("topic") or "/detections (or the params file's input_topics)"
        have = _bag_topics(spec["ppt"], link, env)
        raise TaskError(
            f"no detection frames read: topic {topic} is missing or empty in the bag"
            + (f"; its detection topics: {have}" if have else "; it has no detection topic")
        )
    return out, seconds, (link if link != bag else None)


def _run_parts(dataset: str) -> list[tuple[str, str]]:
    """(part, manifest) paths of a `ppt run`'s dataset, a Hive tree with one partition (the
    source's name, the log's), in part order."""
    parts = sorted(glob.glob(os.path.join(glob.escape(dataset), "source=*", "log=*", "part-*.parquet")))
    dirs = {os.path.dirname(p) for p in parts}
    if len(dirs) > 1:
        raise TaskError(f"ppt run wrote {len(dirs)} partitions, expected one: {sorted(dirs)}")
    return [(p, os.path.join(os.path.dirname(p), "_" + os.path.basename(p)[: -len(".parquet")] + ".manifest.json"))
            for p in parts]


def _commit(spec: dict, out: str, store) -> dict:
    src = spec["source"]["name"]
    log = spec["log"]
    run_parts = _run_parts(os.path.join(out, "dataset"))
    part_dir = layout.partition(src, log)
    parts = []
    staged = store.staging(src, log) if run_parts else None
    for n, (table, man_path) in enumerate(run_parts):
        shard = os.path.basename(table)
        try:
            with open(man_path) as f:
                manifest = json.load(f)
        except (OSError, ValueError) as e:
            raise TaskError(f"{shard}: unreadable manifest {os.path.basename(man_path)}: {e}") from None
        digest = sha256_file(table)
        want = manifest.get("table_sha256")
        if want and want != digest:
            raise TaskError(f"{shard}: sha256 {digest} != its manifest's {want}")
        if spec.get("linked") and manifest.get("provenance", {}).get("source_bag") == spec["linked"]:
            # ppt ran on a link named after the log (or a download): the provenance names the bag.
            manifest["provenance"]["source_bag"] = spec["bag"]
            with open(man_path, "w") as f:
                f.write(json.dumps(manifest, indent=2) + "\n")
        store.put_staged(man_path, f"{staged}/{layout.part_manifest_name(n)}")
        store.put_staged(table, f"{staged}/{layout.part_name(n)}")
        parts.append({
            "name": layout.part_name(n),
            "manifest": layout.part_manifest_name(n),
            "shard": shard,
            "rows": int(manifest.get("rows", 0)),
            "tracks": int(manifest.get("tracks", 0)),
            "bytes": os.path.getsize(table),
            "sha256": digest,
        })
    if staged:
        # Every part and manifest at once: the staging folder becomes the partition.
        store.publish(staged, part_dir)
    return {"parts": parts, "rows": sum(p["rows"] for p in parts), "tracks": sum(p["tracks"] for p in parts)}


def run_task(spec: dict) -> dict:
    """Runs and commits one (bag, source); returns the result (never raises)."""
    started = time.time()
    t0 = time.monotonic()
    res = {
        "bag": spec["bag"],
        "log": spec["log"],
        "source": spec["source"]["name"],
        "attempt": spec.get("attempt", 1),
        "host": socket.gethostname(),
        "pid": os.getpid(),
        "started": started,
    }
    env = dict(os.environ)
    env["NO_COLOR"] = "1"
    work = None
    store = None
    wrote = False
    try:
        store = layout.open_store(spec["dest"])
        # Leftovers of an attempt that did not commit (a partition without its commit record,
        # staging folders of a killed job) are not part of the dataset: remove them.
        res["removed_leftovers"] = store.remove_partition(res["source"], res["log"])
        tmp_root = spec.get("tmp") or None
        if tmp_root:
            os.makedirs(tmp_root, exist_ok=True)
        work = tempfile.mkdtemp(prefix="ppt-fleet-", dir=tmp_root)
        out, ppt_seconds, linked = _run_ppt(spec, work, env)
        wrote = True
        committed = _commit(dict(spec, linked=linked), out, store)
        finished = time.time()
        record = {
            "schema_version": 1,
            "source": res["source"],
            "log": res["log"],
            "bag": spec["bag"],
            "source_args": spec["source"]["args"],
            "source_topic": spec["source"].get("topic"),
            "ppt": spec["ppt"],
            "ppt_version": _ppt_version(spec["ppt"], env),
            "ppt_seconds": round(ppt_seconds, 4),
            "seconds": round(time.monotonic() - t0, 4),
            "started": started,
            "finished": finished,
            "attempt": res["attempt"],
            "host": res["host"],
            **committed,
        }
        store.put_json(record, layout.commit_path(res["source"], res["log"]))
        res.update(status="committed", rows=committed["rows"], tracks=committed["tracks"],
                   parts=len(committed["parts"]), ppt_seconds=ppt_seconds)
    except TaskError as e:
        res.update(status="failed", error=str(e), retry=not isinstance(e, NotRetryable))
    except Exception as e:  # anything else is still this task's failure, with its trace
        res.update(status="failed", error=f"{type(e).__name__}: {e}\n" + _tail(traceback.format_exc(), 6))
    finally:
        if res.get("status") != "committed" and wrote and store is not None:
            # Do not leave the parts of an uncommitted (bag, source) for readers.
            try:
                store.remove_partition(res["source"], res["log"])
            except Exception:
                pass
        if work:
            shutil.rmtree(work, ignore_errors=True)
    res["finished"] = time.time()
    res["seconds"] = time.monotonic() - t0
    return res
