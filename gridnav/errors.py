"""The exceptions gridnav raises for bad input.

The CLI turns every :class:`GridnavError` into a one-line message and a non-zero exit, with
no traceback: these are expected errors, caused by the user's files or options.
"""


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


def describe(error: BaseException) -> str:
    """One line for an exception gridnav did not foresee: the file when known, the problem,
    and the fix for the common ones (a full disk, a read-only folder, a locked file)."""
    import errno
    import re

    text = " ".join(str(error).split())
    if isinstance(error, OSError):
        name = error.filename
        if name is None:
            found = re.search(r"(?:filename|name) = '([^']+)'", text)
            name = found.group(1) if found else None
        where = f"{_target(name)}: " if name else ""
        code = error.errno
        if code is None:
            found = re.search(r"errno = (\d+)", text)
            code = int(found.group(1)) if found else None
        if code in (errno.ENOSPC, errno.EDQUOT):
            return f"{where}no space left on the device; free some space or write elsewhere (nothing was written)"
        if code == errno.EROFS:
            return f"{where}read-only file system; write the output somewhere else"
        if code in (errno.EACCES, errno.EPERM):
            return f"{where}permission denied; check the file's and its folder's permissions"
        if "unable to lock file" in text or code in (errno.EAGAIN, errno.EWOULDBLOCK):
            return (f"{where}the file is locked by another process (HDF5 file locking); wait for it to finish, "
                    f"or set HDF5_USE_FILE_LOCKING=FALSE on a file system that cannot lock")
        problem = error.strerror if error.strerror and not text else _short(text)
        return f"{where}{problem}"
    if isinstance(error, MemoryError):
        return "out of memory: the input is larger than this machine can hold; try a smaller input or option"
    if isinstance(error, UnicodeDecodeError):
        return f"a text file is not UTF-8 ({_short(text)}); save it as UTF-8"
    return f"unexpected {type(error).__module__}.{type(error).__name__}: {_short(text)}"


def _short(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit] + "..."


def _target(name) -> str:
    """The output a temporary ``.NAME.partial-PID`` stands for, else the name itself."""
    import re
    from pathlib import Path

    path = Path(str(name))
    found = re.fullmatch(r"\.(.+)\.partial-\d+", path.name)
    return str(path.with_name(found.group(1))) if found else str(path)
