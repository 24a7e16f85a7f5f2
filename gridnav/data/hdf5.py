"""The HDF5 helpers under gridnav's readers and writers: which errors mean a file part of
which cannot be read (:data:`READ_ERRORS`, :func:`unreadable`), why a path does not open as
HDF5 (:func:`open_problems`), a dataset that was never completely written
(:func:`storage_problems`) and reading rows of a dataset (:func:`read_rows`)."""

import errno
import math
from pathlib import Path

import h5py
import numpy as np

from gridnav.errors import one_line

#: The exceptions h5py raises for a file (or a part of one) it cannot read.
READ_ERRORS = (OSError, RuntimeError, KeyError, ValueError, TypeError)


def unreadable(error) -> str:
    """The problem of a file part of which h5py cannot read."""
    text = one_line(error)[:200]
    return f"part of the file cannot be read ({text}); it is probably truncated or corrupt: write it again"


def open_problems(path) -> str | None:
    """Why ``path`` cannot be opened as an HDF5 file, or None."""
    path = Path(path)
    if not path.exists():
        return "no such file"
    if not path.is_file():
        return "not a file"
    try:
        if not h5py.is_hdf5(path):
            return "not an HDF5 file (no HDF5 signature); a gridnav grid file is HDF5 (.h5)"
        with h5py.File(path, "r"):
            pass
    except OSError as error:
        text = one_line(error)[:200]
        if "unable to lock file" in text:
            return ("is locked by another process (HDF5 file locking): wait for the writer to finish, or set "
                    "HDF5_USE_FILE_LOCKING=FALSE on a file system that cannot lock")
        if error.errno in (errno.EACCES, errno.EPERM):
            return "cannot be read: permission denied"
        return f"cannot be opened as HDF5 ({text}); the file is probably truncated or corrupt: write it again"
    return None


def storage_problems(name, item: h5py.Dataset) -> list[str]:
    """A dataset whose data was never (fully) written: unallocated chunks read as zeros."""
    if item.size == 0:
        return []
    if item.chunks is None:
        if item.id.get_storage_size() < item.size * item.dtype.itemsize and item.external is None:
            return [f"{name} declares {item.shape} but holds only {item.id.get_storage_size()} bytes of data: "
                    f"it was never completely written"]
        return []
    expected = math.prod(math.ceil(s / c) for s, c in zip(item.shape, item.chunks))
    allocated = item.id.get_num_chunks()
    if allocated < expected:
        return [f"{name} declares {item.shape} but only {allocated} of its {expected} chunks were written: "
                f"the writer stopped before the end"]
    return []


def read_rows(dataset: h5py.Dataset, states: np.ndarray) -> np.ndarray:
    """Rows ``states`` (increasing) of a dataset: one slice read when they are consecutive."""
    if len(states) and states[-1] - states[0] == len(states) - 1:
        return dataset[int(states[0]):int(states[-1]) + 1]
    return dataset[np.asarray(states)]
