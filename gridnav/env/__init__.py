"""The environments over grid files: what an agent steps.

- :mod:`gridnav.env.environments`: the grid files as the environments hold them, loaded into
  memory once with every view resized (``load_environments``, ``Environment``,
  ``optimal_actions``);
- :mod:`gridnav.env.grid_env`: ``GridNavEnv``, one episode at a time (gymnasium API; the
  environment contract is its module docstring);
- :mod:`gridnav.env.vector_env`: ``GridVectorEnv``, B episodes at once as tensors (needs torch);
- :mod:`gridnav.env.rewards`: the reward's terms and defaults (``Rewards``).

``from gridnav.env import GridNavEnv`` (and the other names above) is the public path.
"""

import importlib

from gridnav.env.environments import Environment, load_environments, optimal_actions
from gridnav.env.grid_env import GridNavEnv
from gridnav.env.rewards import Rewards

__all__ = ["Environment", "GridNavEnv", "GridVectorEnv", "Rewards", "load_environments", "optimal_actions",
           "resolve_device"]


def __getattr__(name):
    """``GridVectorEnv`` and ``resolve_device``, imported on first use: the vector environment
    needs torch, which the data toolkit does not."""
    if name in ("GridVectorEnv", "resolve_device"):
        return getattr(importlib.import_module("gridnav.env.vector_env"), name)  # torch: deferred, see the docstring
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
