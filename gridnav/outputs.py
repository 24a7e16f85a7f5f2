"""How gridnav writes files: never over an input, never half-written, never left behind.

Every output is written under a temporary name in the target's folder
(``.NAME.partial-PID``) and renamed onto the target only when complete (:func:`publish`,
with fsyncs). The temporary is removed on every exit path that Python sees: an error, a
full disk, Ctrl-C, and SIGTERM (which :func:`handle_signals` turns into
:class:`Interrupted`). A SIGKILL cannot be seen; the next run that writes the same target
removes temporaries whose process is dead (:func:`partial_path`). Before anything is
written, :func:`refuse_inputs` refuses an output that resolves to one of the inputs, and
:func:`check_free_space` a write that cannot fit.

Signals: in the critical section of a publish (the final flush, close and rename),
SIGINT and SIGTERM are deferred until it ends, then raised. A signal whose exception was
swallowed (h5py runs some code in weakref callbacks, where Python only prints exceptions)
is still remembered: :func:`publish` refuses to rename after any signal.
"""

import glob
import hashlib
import os
import re
import shutil
import signal
import sys
import threading
from contextlib import contextmanager, suppress
from pathlib import Path

from gridnav.errors import GridnavError, os_problem

PARTIAL = re.compile(r"\.(?P<name>.+)\.partial-(?P<pid>\d+)")


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived: unwind, removing temporaries, and exit 128 + signal."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    def __str__(self):
        return f"interrupted by {signal.Signals(self.signum).name}"


_state = {"deferring": 0, "pending": None, "received": None}


def _handler(signum, frame):
    _state["received"] = signum
    if _state["deferring"]:
        _state["pending"] = signum
        return
    raise Interrupted(signum)


@contextmanager
def handle_signals():
    """Turn SIGINT and SIGTERM into :class:`Interrupted` while the block runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _handler) for s in (signal.SIGINT, signal.SIGTERM)}
    _state.update(received=None, pending=None)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _state.update(received=None, pending=None)  # a signal counts only within the block it came in


def interrupted() -> int | None:
    """The signal received since :func:`handle_signals` began, even if its exception was swallowed."""
    return _state["received"]


@contextmanager
def deferred_signals():
    """Hold SIGINT and SIGTERM until the block ends, then raise :class:`Interrupted`."""
    _state["deferring"] += 1
    try:
        yield
    finally:
        _state["deferring"] -= 1
        pending, _state["pending"] = _state["pending"], None
        if pending is not None and not _state["deferring"]:
            raise Interrupted(pending)


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(path: Path) -> list[Path]:
    """Remove temporaries of ``path`` left by processes that no longer run; returns them."""
    path = Path(path)
    removed = []
    try:
        candidates = list(path.parent.glob(f".{glob.escape(path.name)}.partial-*"))
    except OSError:
        return removed
    for candidate in candidates:
        match = PARTIAL.fullmatch(candidate.name)
        if not match or match["name"] != path.name:
            continue
        pid = int(match["pid"])
        if pid == os.getpid() or pid_alive(pid):
            continue
        try:
            if candidate.is_dir() and not candidate.is_symlink():  # a folder being made (import-mesh)
                shutil.rmtree(candidate)
            else:
                discard(candidate)
            removed.append(candidate)
        except OSError:
            pass
    return removed


def check_output(path) -> Path:
    """Refuse, before any work, an output path that cannot be written: a missing or read-only
    folder, or a folder at the path itself."""
    path = Path(path)
    folder = path.parent
    if not folder.is_dir():
        raise GridnavError(f"{path}: the folder {folder} does not exist (create it first)")
    if path.is_dir():
        raise GridnavError(f"{path}: is a folder; give a file name such as {path / 'out.h5'}")
    check_writable(folder, path)
    return path


def check_output_folder(folder) -> Path:
    """Refuse, before any work and without creating anything, an output folder that cannot be
    made or written: a file at its path or above it, or a read-only or forbidden nearest
    existing folder. :func:`output_folder` makes it when the outputs are written."""
    folder = Path(folder)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise GridnavError(f"{folder}: {existing} is a file, not a folder; give another output folder")
    check_writable(existing, folder)
    return folder


@contextmanager
def output_folder(folder):
    """Make ``folder`` (and its parents) for the outputs written inside the block; on an error,
    remove again every folder it made that is still empty, so that a command that fails leaves
    no empty output folder behind."""
    folder = Path(folder)
    made = []
    for level in [folder, *folder.parents]:
        if level.exists():
            break
        made.append(level)
    folder.mkdir(parents=True, exist_ok=True)
    try:
        yield folder
    except BaseException:
        for level in made:  # deepest first
            with suppress(OSError):
                level.rmdir()  # only while empty
        raise


def partial_path(path) -> Path:
    """The temporary name ``path`` is written under (:func:`check_output` first); removes
    stale temporaries of ``path`` left by dead processes."""
    path = check_output(path)
    remove_stale_partials(path)
    return path.with_name(f".{path.name}.partial-{os.getpid()}")


def check_writable(folder: Path, path: Path | None = None):
    """Refuse a folder gridnav cannot create files in (read-only file system, no permission)."""
    probe = Path(folder) / f".gridnav-write-test-{os.getpid()}"
    try:
        probe.touch()
        probe.unlink()
    except OSError as error:
        raise GridnavError(f"{path or folder}: cannot write in {folder} ({os_problem(error)}); "
                           f"write the output somewhere else") from None


def check_free_space(path, need_bytes: int, what: str = "the output"):
    """Refuse a write of about ``need_bytes`` that the file system holding ``path`` cannot take."""
    folder = Path(path).parent
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if need_bytes > free:
        raise GridnavError(f"{path}: {what} needs about {_size(need_bytes)} but only {_size(free)} is free on "
                           f"the file system of {folder}; free some space or write elsewhere (nothing was written)")


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024


def discard(tmp: Path):
    """Remove a temporary: truncate it first, so that its space is freed even while a handle
    (HDF5's, being closed after a failed write) still holds it, then unlink it."""
    tmp = Path(tmp)
    with suppress(OSError):
        os.truncate(tmp, 0)
    tmp.unlink(missing_ok=True)


def publish(tmp: Path, path: Path):
    """fsync a finished temporary, rename it onto ``path`` and fsync the folder (signals deferred).
    After any signal, the temporary is removed instead and :class:`Interrupted` raised."""
    with deferred_signals():
        try:
            if interrupted() is not None:
                raise Interrupted(interrupted())
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path)
        except BaseException:
            discard(tmp)
            raise
        dir_fd = os.open(Path(path).parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


@contextmanager
def atomic_output(path):
    """Yield a temporary path to write; on success it replaces ``path``, on any error it is removed."""
    path = Path(path)
    tmp = partial_path(path)
    try:
        yield tmp
    except BaseException:
        discard(tmp)
        raise
    publish(tmp, path)


def same_file(a, b) -> bool:
    """Whether two paths name the same file (through links, ``..`` or another spelling)."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def refuse_inputs(output, inputs, option: str = "-o"):
    """Refuse an output path that resolves to one of the input files ``inputs``."""
    if output is None:
        return
    for item in inputs:
        if isinstance(item, str) and item.lower().startswith(("http://", "https://")):
            continue  # a file on a server is never overwritten here
        if item is not None and same_file(output, item):
            raise GridnavError(f"{output}: {option} is the input file {item}; writing it would destroy the "
                               f"input: choose another output path")


_hdf5 = {"unclosed": False, "console": False, "held": []}


def hold_until_exit(error: BaseException):
    """In the ``gridnav`` script, keep a failed command's exception alive until the process
    exits. Its traceback holds the frames of the failed write and so the h5py objects they
    named; freeing them after HDF5 failed to close their file (a full disk) makes HDF5 touch
    the broken file and crash (SIGSEGV) after the one-line error was printed. The script then
    leaves through ``os._exit``, so they are never freed (see :func:`hdf5_unclosed`). In a
    library or test process nothing is held."""
    if _hdf5["console"]:
        _hdf5["held"].append(error)


def release_multiprocessing():
    """For an exit through ``os._exit``: what the interpreter's own exit does for
    multiprocessing (stop the child processes, unlink the semaphores of its queues, events and
    shared values). Without it its resource tracker prints a warning of "leaked semaphore
    objects" after the one-line error of an interrupted training."""
    util = sys.modules.get("multiprocessing.util")
    if util is not None:
        util._exit_function()


def mark_hdf5_unclosed():
    """Record that HDF5 failed to close a file (after a failed write): see :func:`gridnav.cli.console`."""
    _hdf5["unclosed"] = True


def hdf5_unclosed(failed: bool = True) -> bool:
    """Whether the interpreter should exit without HDF5's own clean-up: HDF5 failed to close a
    file, or a ``failed`` command had h5py loaded. After a failed write HDF5 can keep a file
    that no h5py id names any more (so no query finds it) and crash (SIGSEGV or SIGBUS) when
    its exit handler or the interpreter's finalisation touches it; asking HDF5 which files are
    open can itself touch it. Every temporary is removed before this point."""
    return bool(_hdf5["unclosed"]) or (failed and "h5py" in sys.modules)


def quiet_unraisable(unraisable):
    """Drop what the command already reports in its one line: a signal whose exception arrived
    inside a callback Python cannot raise from (weakref and ``__del__`` callbacks; the signal
    is remembered, see :func:`interrupted`), and the errors h5py reports while deallocating a
    file whose close failed. Print any other as Python does."""
    if isinstance(unraisable.exc_value, Interrupted):
        return
    if "h5py" in repr(getattr(unraisable, "object", "")) and isinstance(unraisable.exc_value, (OSError, RuntimeError)):
        mark_hdf5_unclosed()
        return
    sys.__unraisablehook__(unraisable)


def quiet_excepthook(kind, value, tb):
    """Cython prints the traceback of an error in h5py's ``__dealloc__`` through sys.excepthook
    before reporting it as unraisable: drop those (see :func:`quiet_unraisable`)."""
    import traceback

    frames = traceback.extract_tb(tb) if tb is not None else []
    if isinstance(value, (OSError, RuntimeError)) and any(f.name.endswith("_dealloc") and "h5py" in f.filename
                                                          for f in frames):
        mark_hdf5_unclosed()
        return
    sys.__excepthook__(kind, value, tb)


@contextmanager
def atomic_outputs(paths):
    """:func:`atomic_output` for several files that belong together: yields their temporaries,
    and publishes them all only when every one was written (none on an error)."""
    paths = [Path(p) for p in paths]
    temps = []
    try:
        for path in paths:
            temps.append(partial_path(path))
        yield temps
    except BaseException:
        for tmp in temps:
            discard(tmp)
        raise
    with deferred_signals():
        for i, (tmp, path) in enumerate(zip(temps, paths)):
            try:
                publish(tmp, path)
            except BaseException:
                for rest in temps[i + 1:]:
                    discard(rest)
                raise


#: Set (to anything but "" or "0") to record the full paths of a file's inputs in its provenance.
FULL_PATHS_ENV = "GRIDNAV_FULL_PATHS"


def provenance_path(path) -> str | None:
    """How a file's provenance records the input or output ``path``: its name alone, so that a
    file shared with others does not carry the writer's folders (its SHA-256 says which file it
    was); the full path where the user asks for it (``gridnav --full-paths``, or
    ``GRIDNAV_FULL_PATHS=1``). URLs are kept whole; None stays None."""
    if path is None:
        return None
    text = str(path)
    if text.lower().startswith(("http://", "https://")) or os.environ.get(FULL_PATHS_ENV, "") not in ("", "0"):
        return text
    return Path(text).name


def file_sha256(path) -> str:
    """Hex SHA-256 of a file's bytes, for provenance."""
    digest = hashlib.sha256()
    with open(path, "rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
