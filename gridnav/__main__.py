"""``python -m gridnav``: the command line."""

from gridnav.cli import console

console()
