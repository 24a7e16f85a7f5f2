"""SHA-256 of each dataset's stored bytes, recorded by the writers and checked by ``validate --verify``.

A dataset's checksum (its ``sha256`` attribute, 64 hex digits) is the SHA-256 of its bytes as
stored in the file, so that a reader checks what it received without decompressing
anything and whatever filters the writer chose:

- a chunked dataset: every stored chunk's bytes (compressed, with its Fletcher-32 checksum,
  exactly as on disk) in increasing order of the chunk's offset in the dataset (C order of
  the chunk grid); with plain h5py, ``dataset.id.read_direct_chunk(offset)[1]`` per chunk;
- a contiguous dataset: its data bytes as stored (``dataset[()].tobytes()`` for the
  little-endian types gridnav writes).

Attributes (the dataset card among them) are not covered, so ``gridnav annotate`` keeps the
checksums true. Files written before checksums, or by tools that do not record them, have
none: :func:`verify` says so.
"""

import hashlib
import os
import re

import numpy as np

from gridnav.data.hdf5 import READ_ERRORS
from gridnav.data.transport import is_url, open_hdf5
from gridnav.errors import one_line

#: The attribute each dataset's checksum is stored in.
ATTR = "sha256"
_HEX = re.compile(r"[0-9a-f]{64}")


def datasets(f) -> list:
    """Every dataset in an open HDF5 file, in name order."""
    import h5py

    found = []
    f.visititems(lambda name, item: found.append(item) if isinstance(item, h5py.Dataset) else None)
    return sorted(found, key=lambda d: d.name)


def _chunks(dset) -> list[tuple[tuple, int, int]]:
    """(chunk offset, byte offset, size) of every stored chunk, in chunk-offset order."""
    found = []
    try:
        dset.id.chunk_iter(lambda info: found.append((tuple(info.chunk_offset), info.byte_offset, info.size)))
    except (AttributeError, NotImplementedError):  # HDF5 before 1.14: one query per chunk
        for index in range(dset.id.get_num_chunks()):
            info = dset.id.get_chunk_info(index)
            found.append((tuple(info.chunk_offset), info.byte_offset, info.size))
    return sorted(found)


def stored_sha256(dset, fd: int | None = None) -> str:
    """Hex SHA-256 of a dataset's stored bytes (see the module docstring). ``fd``: a file
    descriptor of the same file opened for reading, for fast direct reads of the bytes."""
    digest = hashlib.sha256()
    if dset.chunks is not None:
        for offset, where, size in _chunks(dset):
            data = os.pread(fd, size, where) if fd is not None else dset.id.read_direct_chunk(offset)[1]
            if len(data) != size:
                raise OSError(f"{dset.name}: the file ends inside a chunk (truncated)")
            digest.update(data)
        return digest.hexdigest()
    where, size = dset.id.get_offset(), dset.id.get_storage_size()
    if fd is not None and where is not None and dset.external is None:
        data = os.pread(fd, size, where)
        if len(data) != size:
            raise OSError(f"{dset.name}: the file ends inside the data (truncated)")
        digest.update(data)
    elif dset.size:
        digest.update(np.ascontiguousarray(dset[()]).tobytes())
    return digest.hexdigest()


def record(f, path) -> dict:
    """Compute and store the checksum of every dataset of the open, flushed file ``f`` (at
    ``path``); returns {name: hex digest}."""
    with open(path, "rb") as raw:
        digests = {d.name: stored_sha256(d, raw.fileno()) for d in datasets(f)}
    for name, value in digests.items():
        f[name].attrs[ATTR] = value
    return digests


def verify(path) -> tuple[list[str], list[str]]:
    """(problems, unverified) of the grid file at ``path``: each dataset whose stored bytes
    differ from its recorded checksum (or cannot be read), and the datasets that have no
    checksum to check."""
    from contextlib import ExitStack


    problems, unverified = [], []
    with ExitStack() as stack:
        remote = []
        f = stack.enter_context(open_hdf5(path, remote))
        for handle in remote:
            stack.callback(handle.close)
        fd = None if is_url(path) else stack.enter_context(open(path, "rb")).fileno()  # over HTTP: through h5py
        for dset in datasets(f):
            recorded = dset.attrs.get(ATTR)
            if recorded is None:
                unverified.append(dset.name.lstrip("/"))
                continue
            recorded = recorded.decode() if isinstance(recorded, bytes) else str(recorded)
            name = dset.name.lstrip("/")
            if not _HEX.fullmatch(recorded):
                problems.append(f"{name}: its sha256 attribute {recorded[:80]!r} is not 64 hex digits")
                continue
            try:
                actual = stored_sha256(dset, fd)
            except READ_ERRORS as error:
                problems.append(f"{name}: its stored bytes cannot be read ({one_line(error)[:120]}); "
                                f"the file is truncated or damaged: fetch or write it again")
                continue
            if actual != recorded:
                problems.append(f"{name}: its stored bytes differ from the checksum recorded when the file was "
                                f"written (SHA-256 {recorded[:12]}... recorded, {actual[:12]}... now): the file "
                                f"was changed or damaged since; fetch or write it again")
    return problems, unverified
