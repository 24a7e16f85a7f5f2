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
