"""The exceptions gridnav raises for bad input, and how it describes the ones it did not foresee.

The CLI turns every :class:`GridnavError` into a one-line message and a non-zero exit, with
no traceback: these are expected errors, caused by the user's files or options.
"""

import errno


class GridnavError(Exception):
    """A user-facing error: the message names the file, the problem and the fix."""


class GridFileError(GridnavError):
    """A grid file that cannot be read as schema v1."""

    def __init__(self, path, problem: str, hint: str | None = None):
        self.path = str(path)
        self.problem = problem
        self.hint = hint
        message = f"{self.path}: {problem}"
        if hint:
            message += f" ({hint})"
        super().__init__(message)


_SPACE = "free some space or write elsewhere (nothing was written)"
_PERMISSIONS = "check the file's and its folder's permissions"
#: errno -> (short reason, fix or None): what `os_problem` and `describe` say of an OSError.
OS_PROBLEMS = {
    errno.ENOSPC: ("no space left on the device", _SPACE), errno.EDQUOT: ("disk quota exceeded", _SPACE),
    errno.EROFS: ("read-only file system", "write the output somewhere else"),
    errno.EACCES: ("permission denied", _PERMISSIONS), errno.EPERM: ("permission denied", _PERMISSIONS),
    errno.ENOENT: ("no such file or folder", None), errno.EISDIR: ("is a folder", None),
    errno.ENOTDIR: ("not a folder", None),
}


def os_problem(error: OSError) -> str:
    """A short reason for an OSError, such as 'read-only file system'."""
    known = OS_PROBLEMS.get(error.errno)
    return known[0] if known else (error.strerror or str(error).split("\n")[0])


def read_text(path, what: str) -> str:
    """The UTF-8 text of a user's file (a config, a calibration, a side file), or one error naming it."""
    from pathlib import Path

    try:
        return Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise GridnavError(f"{path}: the {what} is not UTF-8 text (byte {error.start}); save it as UTF-8") from None
    except OSError as error:
        raise GridnavError(f"{path}: cannot read the {what} ({os_problem(error)})") from None


#: A module gridnav imports only where a command needs it -> (what it is, the extra that installs it).
EXTRAS = {
    "mujoco": ("MuJoCo", "render"), "simplejpeg": ("simplejpeg (strict JPEG decoding)", "real"),
    "torch": ("PyTorch", "train"), "matplotlib": ("matplotlib", "train"),
    "tensorboard": ("TensorBoard", "tensorboard"), "trimesh": ("trimesh", "render"), "PIL": ("Pillow", "render"),
}


def missing_extra(error: BaseException) -> str | None:
    """What to install for a ModuleNotFoundError of an optional dependency (None for others)."""
    if not isinstance(error, ModuleNotFoundError) or not error.name:
        return None
    known = EXTRAS.get(error.name.split(".")[0])
    if known is None:
        return None
    what, extra = known
    return (f"this command needs {what}, which is not installed: pip install 'gridnav[{extra}]' "
            f"(or 'gridnav[all]' for every command)")


def describe(error: BaseException) -> str:
    """One line for an exception gridnav did not foresee: the file when known, the problem,
    and the fix for the common ones (a full disk, a read-only folder, a locked file, a
    missing optional dependency)."""
    import re

    extra = missing_extra(error)
    if extra:
        return extra
    if isinstance(error, GridnavError):  # foreseen after all (a library callback passed it on): its own words
        return one_line(error)
    text = one_line(error)
    if isinstance(error, OSError) or re.search(r"errno = \d+", text):  # h5py raises some OS errors as RuntimeError
        name = getattr(error, "filename", None)
        if name is None:
            found = re.search(r"(?:filename|name) = '([^']+)'", text)
            name = found.group(1) if found else None
        where = f"{_target(name)}: " if name else ""
        code = getattr(error, "errno", None)
        if code is None:
            found = re.search(r"errno = (\d+)", text)
            code = int(found.group(1)) if found else None
        reason, fix = OS_PROBLEMS.get(code, (None, None))
        if fix:
            return f"{where}{reason}; {fix}"
        if "unable to lock file" in text or code in (errno.EAGAIN, errno.EWOULDBLOCK):
            return (f"{where}the file is locked by another process (HDF5 file locking); wait for it to finish, "
                    f"or set HDF5_USE_FILE_LOCKING=FALSE on a file system that cannot lock")
        strerror = getattr(error, "strerror", None)
        problem = strerror if strerror and not text else _short(text)
        return f"{where}{problem}"
    if isinstance(error, MemoryError):
        return "out of memory: the input is larger than this machine can hold; try a smaller input or option"
    if isinstance(error, UnicodeDecodeError):
        return f"a text file is not UTF-8 ({_short(text)}); save it as UTF-8"
    return f"unexpected {type(error).__module__}.{type(error).__name__}: {_short(text)}"


def one_line(value) -> str:
    """``str(value)`` on one line, its runs of white space (newlines included) one space each:
    how a message quotes an error from a library."""
    return " ".join(str(value).split())


def _short(text: str, limit: int = 300) -> str:
    text = one_line(text)
    return text if len(text) <= limit else text[:limit] + "..."


def _target(name) -> str:
    """The output a temporary ``.NAME.partial-PID`` stands for, else the name itself."""
    import re
    from pathlib import Path

    path = Path(str(name))
    found = re.fullmatch(r"\.(.+)\.partial-\d+", path.name)
    return str(path.with_name(found.group(1))) if found else str(path)
