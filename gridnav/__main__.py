"""``python -m gridnav``: the command line."""

from .cli import console

console()
