"""The dataset folder: its layout, and atomic writes to it.

    DEST/source=<source>/log=<log>/part-NNNNN.parquet        a shard's trajectories.parquet
    DEST/source=<source>/log=<log>/_part-NNNNN.manifest.json that shard's manifest.json
    DEST/_commits/<source>/<log>.json                         the (bag, source) commit record
    DEST/_summary.json                                        the last job's summary

On a file system, a (bag, source)'s parts are written into a hidden staging folder beside their partition,
`DEST/source=<source>/.log=<log>.staging-<pid>-<hex>/`, and that folder is renamed to `log=<log>`
in one step once every part and manifest is in it, so a reader sees all of a partition's parts or
none of them. pyarrow.dataset skips path components that start with `.` or `_`; a glob of
`source=*/log=*/*.parquet` (DuckDB, Polars) cannot match a staging folder. Other files (commit
records, the summary) are written under a temporary name in their own folder (`.NAME.tmp-...`)
and renamed into place. The commit record is written last: a (bag, source) without it is not
committed, and its partition, if a killed job left one, is removed and redone by the next run.

Under s3://BUCKET/PREFIX (`S3Store`) there is no rename: each part and manifest is one PUT (an
object is never visible half-written), a (bag, source)'s parts are staged on the worker and
uploaded once they are all there, and the commit record is still written last. A reader that
lists `source=*/log=*/` can see a pair's first parts before its last; readers that go through the
commit records (ppt's, and `ppt_fleet.dataset.committed_parts`) see a pair whole or not at all.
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


def staging_prefix(log: str) -> str:
    return f".log={log}.staging-"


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

    def staging(self, source: str, log: str) -> str:
        """A new, empty staging folder for the partition of (source, log); its relative path."""
        rel = f"source={source}/{staging_prefix(log)}{os.getpid()}-{uuid.uuid4().hex[:8]}"
        os.makedirs(os.path.join(self.root, rel))
        return rel

    def put_staged(self, local: str, rel: str) -> None:
        """Copies a file into a staging folder (no reader sees it before `publish`)."""
        final = os.path.join(self.root, rel)
        with open(local, "rb") as src, open(final, "wb") as dst:
            shutil.copyfileobj(src, dst, 1 << 20)
            dst.flush()
            os.fsync(dst.fileno())

    def publish(self, staged: str, rel: str) -> None:
        """Renames the staging folder `staged` to the partition folder `rel` (which must not
        exist), in one step."""
        src = os.path.join(self.root, staged)
        self._fsync_dir(src)
        os.rename(src, os.path.join(self.root, rel))
        self._fsync_dir(os.path.dirname(os.path.join(self.root, rel)))

    def remove_partition(self, source: str, log: str) -> bool:
        """Removes the partition folder of (source, log) and every staging folder of it that
        an earlier attempt left; True if there was any."""
        top = os.path.join(self.root, f"source={source}")
        found = self.remove_tree(partition(source, log))
        if os.path.isdir(top):
            for name in os.listdir(top):
                if name.startswith(staging_prefix(log)):
                    shutil.rmtree(os.path.join(top, name), ignore_errors=True)
                    found = True
        return found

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


class StoreError(ValueError):
    pass


class S3Store:
    """A dataset under s3://BUCKET/PREFIX (see the module docs and `ppt_fleet.s3`)."""

    def __init__(self, uri: str):
        from . import s3

        try:
            self.fs = s3.filesystem(uri)
            self.base = s3.path_of(uri)
        except s3.S3Error as e:
            raise StoreError(f"--dest {e}") from None
        import pyarrow.fs as pafs

        self._pafs = pafs

    def url(self, rel: str = "") -> str:
        return f"s3://{self.base}/{rel}" if rel else f"s3://{self.base}"

    def _p(self, rel: str) -> str:
        return f"{self.base}/{rel}"

    def put_file(self, local: str, rel: str) -> None:
        with open(local, "rb") as src, self.fs.open_output_stream(self._p(rel)) as dst:
            shutil.copyfileobj(src, dst, 1 << 20)

    def put_bytes(self, data: bytes, rel: str) -> None:
        with self.fs.open_output_stream(self._p(rel)) as dst:
            dst.write(data)

    def put_json(self, obj, rel: str) -> None:
        self.put_bytes((json.dumps(obj, indent=2, sort_keys=True) + "\n").encode(), rel)

    def read_json(self, rel: str):
        if self.fs.get_file_info(self._p(rel)).type != self._pafs.FileType.File:
            return None
        with self.fs.open_input_stream(self._p(rel)) as f:
            return json.loads(f.read())

    def staging(self, source: str, log: str) -> str:
        """A new local folder (on the worker) for the parts of (source, log)."""
        import tempfile

        return tempfile.mkdtemp(prefix=f"ppt-fleet-stage-{source}-")

    def put_staged(self, local: str, rel: str) -> None:
        shutil.copyfile(local, rel)

    def publish(self, staged: str, rel: str) -> None:
        """Uploads every staged file under the partition `rel`, parts first, then removes the
        local staging folder."""
        try:
            names = sorted(os.listdir(staged), key=lambda n: (n.startswith("_"), n))
            for name in names:
                self.put_file(os.path.join(staged, name), f"{rel}/{name}")
        finally:
            shutil.rmtree(staged, ignore_errors=True)

    def _files(self, rel: str) -> list:
        sel = self._pafs.FileSelector(self._p(rel), recursive=True, allow_not_found=True)
        return [f for f in self.fs.get_file_info(sel) if f.type == self._pafs.FileType.File]

    def remove_partition(self, source: str, log: str) -> bool:
        return self.remove_tree(partition(source, log))

    def remove_tree(self, rel: str) -> bool:
        files = self._files(rel)
        for f in files:
            self.fs.delete_file(f.path)
        return bool(files)

    def list_commits(self):
        out = []
        for f in sorted(self._files(COMMITS), key=lambda f: f.path):
            rel = f.path[len(self._p(COMMITS)) + 1:]
            parts = rel.split("/")
            if len(parts) != 2 or parts[1].startswith(".") or not parts[1].endswith(".json"):
                continue
            try:
                rec = self.read_json(f"{COMMITS}/{rel}")
            except (OSError, ValueError):
                rec = None
            out.append((parts[0], parts[1][: -len(".json")], rec))
        return out


def open_store(dest: str):
    """The dataset at `dest`: a folder on a local or shared file system, or s3://BUCKET/PREFIX."""
    if dest.startswith("s3://"):
        return S3Store(dest)
    if "://" in dest:
        scheme = dest.split("://", 1)[0]
        raise StoreError(
            f"--dest {dest}: {scheme}:// is not supported; give a folder on a file system that "
            "every worker mounts at the same path (NFS, EFS, a Kubernetes volume) or s3://BUCKET/PREFIX"
        )
    return LocalStore(dest)
