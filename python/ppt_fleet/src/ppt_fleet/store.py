"""The dataset folder: its layout, and atomic writes to it.

    DEST/source=<source>/log=<log>/part-NNNNN.parquet        a shard's trajectories.parquet
    DEST/source=<source>/log=<log>/_part-NNNNN.manifest.json that shard's manifest.json
    DEST/_commits/<source>/<log>.json                         the (bag, source) commit record
    DEST/_summary.json                                        the last job's summary

Every file is written under a temporary name in its own folder (`.NAME.tmp-...`, which no reader
globbing `*.parquet` and no pyarrow dataset picks up) and renamed into place, so a reader sees a
part whole or not at all. A part's manifest is renamed in before its Parquet file. The commit
record is written last: a (bag, source) without it is not committed, whatever parts it left.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid

COMMITS = "_commits"
SUMMARY = "_summary.json"


def partition(source: str, log: str) -> str:
    return f"source={source}/log={log}"


def part_name(n: int) -> str:
    return f"part-{n:05d}.parquet"


def part_manifest_name(n: int) -> str:
    # `_` first: readers that discover a folder's files (pyarrow.dataset, Spark) skip names that
    # start with `_` or `.`, and would otherwise try to read the manifest as Parquet.
    return f"_part-{n:05d}.manifest.json"


def commit_path(source: str, log: str) -> str:
    return f"{COMMITS}/{source}/{log}.json"


class LocalStore:
    """A dataset folder on a local or shared file system."""

    def __init__(self, root: str):
        self.root = os.path.abspath(root)

    def url(self, rel: str = "") -> str:
        return os.path.join(self.root, rel) if rel else self.root

    def _tmp(self, final: str) -> str:
        d, name = os.path.split(final)
        return os.path.join(d, f".{name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}")

    def _fsync_dir(self, d: str) -> None:
        try:
            fd = os.open(d, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    def put_file(self, local: str, rel: str) -> None:
        final = os.path.join(self.root, rel)
        os.makedirs(os.path.dirname(final), exist_ok=True)
        tmp = self._tmp(final)
        try:
            with open(local, "rb") as src, open(tmp, "wb") as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
                dst.flush()
                os.fsync(dst.fileno())
            os.replace(tmp, final)
        except BaseException:
            _unlink(tmp)
            raise
        self._fsync_dir(os.path.dirname(final))

    def put_bytes(self, data: bytes, rel: str) -> None:
        final = os.path.join(self.root, rel)
        os.makedirs(os.path.dirname(final), exist_ok=True)
        tmp = self._tmp(final)
        try:
            with open(tmp, "wb") as dst:
                dst.write(data)
                dst.flush()
                os.fsync(dst.fileno())
            os.replace(tmp, final)
        except BaseException:
            _unlink(tmp)
            raise
        self._fsync_dir(os.path.dirname(final))

    def put_json(self, obj, rel: str) -> None:
        self.put_bytes((json.dumps(obj, indent=2, sort_keys=True) + "\n").encode(), rel)

    def read_json(self, rel: str):
        try:
            with open(os.path.join(self.root, rel), "rb") as f:
                return json.loads(f.read())
        except FileNotFoundError:
            return None

    def remove_tree(self, rel: str) -> bool:
        """Removes a folder and what is in it; True if there was one."""
        d = os.path.join(self.root, rel)
        if not os.path.exists(d):
            return False
        shutil.rmtree(d)
        return True

    def list_commits(self):
        """(source, log, record or None if unreadable) of every commit record."""
        top = os.path.join(self.root, COMMITS)
        out = []
        if not os.path.isdir(top):
            return out
        for source in sorted(os.listdir(top)):
            sd = os.path.join(top, source)
            if not os.path.isdir(sd):
                continue
            for name in sorted(os.listdir(sd)):
                if name.startswith(".") or not name.endswith(".json"):
                    continue
                try:
                    rec = self.read_json(f"{COMMITS}/{source}/{name}")
                except (OSError, ValueError):
                    rec = None
                out.append((source, name[: -len(".json")], rec))
        return out


def _unlink(p: str) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass


def open_store(dest: str):
    if dest.startswith("s3://"):
        from .s3 import S3Store

        return S3Store(dest)
    if "://" in dest:
        raise ValueError(f"--dest {dest}: only local folders and s3:// are supported")
    return LocalStore(dest)
