"""Real robot photos into grid files (the ``[real]`` extra): ``gridnav import-real``.

- :mod:`~gridnav.real.config`: ``ImportConfig``, the command's typed options;
- :mod:`~gridnav.real.calibration`: ROS ``camera_info`` calibrations and the image transform;
- :mod:`~gridnav.real.importer`: the import itself, phase by phase (shots, decode, grid, write,
  report).

``gridnav.real`` was one module before 0.2's layout; its names are still found here.
"""

import importlib

from gridnav.real.config import ImportConfig

__all__ = ["ImportConfig", "import_real"]


def __getattr__(name):
    """``import_real`` and the former ``gridnav.real`` module's other names (``decode``,
    ``read_blocked``, …), from :mod:`gridnav.real.importer` on first use: it imports numpy,
    which ``gridnav --help`` must not."""
    if name.startswith("__"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module("gridnav.real.importer"), name)  # numpy: deferred, see the docstring
