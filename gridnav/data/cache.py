"""A verified local cache of grid files named by URL: for training, which reads every view,
:func:`fetch` downloads the whole file once into a cache folder (``GRIDNAV_CACHE``, or
``gridnav train --cache DIR``), verifies it against its checksums (:mod:`gridnav.data.checksums`)
and reuses it while the server's copy is unchanged."""

import hashlib
import json
import os
import urllib.parse
from pathlib import Path

from gridnav.data.checksums import verify
from gridnav.data.transport import HTTPFile, RemoteError, is_url
from gridnav.outputs import atomic_output

CACHE_ENV = "GRIDNAV_CACHE"


def cache_folder() -> Path | None:
    folder = os.environ.get(CACHE_ENV)
    return Path(folder) if folder else None


def local_copy(source, echo=None):
    """``source`` itself, or for a URL when a cache folder is set (``GRIDNAV_CACHE``) the path of
    its verified local copy (:func:`fetch`)."""
    folder = cache_folder()
    if not is_url(source) or folder is None:
        return source
    return fetch(source, folder, echo=echo)


def fetch(url: str, folder, *, echo=None) -> Path:
    """The local copy of ``url`` in ``folder``: downloaded whole once, verified against the
    file's checksums, and reused while the server's copy has the same size and ETag or
    Last-Modified (a changed file is downloaded again)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    key = hashlib.sha256(url.encode()).hexdigest()[:16]
    name = Path(urllib.parse.urlsplit(url).path).name or "grid.h5"
    local, meta = folder / f"{key}-{name}", folder / f"{key}-{name}.json"
    probe = HTTPFile(url, block_size=1)
    probe.close()
    current = {"url": url, "size": probe.size, "etag": probe.validator[0], "last_modified": probe.validator[1]}
    if local.is_file() and meta.is_file():
        try:
            if json.loads(meta.read_text()) == current and local.stat().st_size == probe.size:
                return local
        except ValueError:
            pass
    if echo:
        echo(f"downloading {url} ({probe.size / 2**20:.1f} MiB) into {folder}")
    with atomic_output(local) as tmp:
        remote = HTTPFile(url, block_size=8 << 20, cache_bytes=16 << 20)
        try:
            with open(tmp, "wb") as out:
                while block := remote.read(8 << 20):
                    out.write(block)
        finally:
            remote.close()
        problems, unverified = verify(tmp)
        if problems:
            raise RemoteError(f"{url}: the downloaded copy does not match its checksums ({problems[0]}); try again")
        if unverified and echo:
            echo(f"warning: {url}: {len(unverified)} datasets have no checksum; the copy could not be verified")
    with atomic_output(meta) as tmp:
        tmp.write_text(json.dumps(current))
    return local
