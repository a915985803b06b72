"""Object storage (s3://BUCKET/PREFIX) through pyarrow's S3 file system.

Credentials come from the standard AWS environment variables only: AWS_ACCESS_KEY_ID,
AWS_SECRET_ACCESS_KEY (and AWS_SESSION_TOKEN for temporary ones), AWS_REGION or
AWS_DEFAULT_REGION (default us-east-1), and AWS_ENDPOINT_URL for an S3-compatible server
(http:// or https://). Without keys a URI is refused before any request, so a missing variable
is a clear error and not a probe of an instance-metadata service; ppt reads the same variables
(`ppt dataset info s3://...`, `ppt train --data s3://...`).
"""

from __future__ import annotations

import os
from urllib.parse import urlparse


class S3Error(ValueError):
    """A URI that cannot be used (bad form, missing credentials)."""


def is_s3(uri: str) -> bool:
    return uri.startswith("s3://")


def path_of(uri: str) -> str:
    """`BUCKET/PREFIX` of `s3://BUCKET/PREFIX` (no trailing slash)."""
    if not is_s3(uri):
        scheme = uri.split("://", 1)[0]
        raise S3Error(f"{uri}: {scheme}:// is not supported; use a local path or s3://BUCKET/PREFIX")
    rest = uri[len("s3://"):].strip("/")
    if not rest or rest.startswith("/"):
        raise S3Error(f"{uri}: no bucket; expected s3://BUCKET/PREFIX")
    return rest


def check_credentials(uri: str) -> None:
    for var in ("AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY"):
        if not os.environ.get(var):
            raise S3Error(
                f"{uri}: missing credentials: {var} is not set (set AWS_ACCESS_KEY_ID and "
                "AWS_SECRET_ACCESS_KEY, and AWS_SESSION_TOKEN for temporary ones; AWS_ENDPOINT_URL "
                "for an S3-compatible server)")


def filesystem(uri: str):
    """pyarrow's S3FileSystem for `uri`, configured from the environment."""
    path_of(uri)
    check_credentials(uri)
    import pyarrow.fs as pafs

    kwargs = {
        "access_key": os.environ["AWS_ACCESS_KEY_ID"],
        "secret_key": os.environ["AWS_SECRET_ACCESS_KEY"],
        "region": os.environ.get("AWS_REGION") or os.environ.get("AWS_DEFAULT_REGION") or "us-east-1",
    }
    if os.environ.get("AWS_SESSION_TOKEN"):
        kwargs["session_token"] = os.environ["AWS_SESSION_TOKEN"]
    endpoint = os.environ.get("AWS_ENDPOINT_URL")
    if endpoint:
        u = urlparse(endpoint)
        if u.scheme not in ("http", "https") or not u.netloc:
            raise S3Error(f"AWS_ENDPOINT_URL={endpoint}: expected http://HOST:PORT or https://HOST")
        kwargs["endpoint_override"] = u.netloc
        kwargs["scheme"] = u.scheme
    return pafs.S3FileSystem(**kwargs)


def download(uri: str, dest: str) -> str:
    """Downloads the bag at `uri` (a prefix holding a rosbag2 folder, or one .mcap object) into
    the folder `dest` (created); returns `dest`. A URI with no object under it is an error
    naming it."""
    import pyarrow.fs as pafs

    fs = filesystem(uri)
    path = path_of(uri)
    info = fs.get_file_info(path)
    os.makedirs(dest, exist_ok=True)
    if info.type == pafs.FileType.File:
        files = [(path, os.path.basename(path))]
    else:
        sel = pafs.FileSelector(path, recursive=True, allow_not_found=True)
        files = [(f.path, os.path.relpath(f.path, path)) for f in fs.get_file_info(sel)
                 if f.type == pafs.FileType.File]
    if not files:
        raise FileNotFoundError(f"bag not found: {uri} (no object under it)")
    for src, rel in files:
        local = os.path.join(dest, rel)
        os.makedirs(os.path.dirname(local), exist_ok=True)
        with fs.open_input_stream(src) as i, open(local, "wb") as o:
            while True:
                chunk = i.read(1 << 20)
                if not chunk:
                    break
                o.write(chunk)
    return dest
