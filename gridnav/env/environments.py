"""The grid files as the environments step them: loaded into memory once, every view resized
once to the input size, the targets checked. :class:`gridnav.env.GridNavEnv` (one episode)
and :class:`gridnav.env.vector_env.GridVectorEnv` (B episodes as tensors) both step these;
:func:`optimal_actions` gives the next-best actions of a shortest path."""

from dataclasses import dataclass

import numpy as np

from gridnav.data.cache import local_copy
from gridnav.data.dataset import available_memory, load_grid
from gridnav.errors import GridFileError, GridnavError


@dataclass
class Environment:
    """One grid file in memory, as the environment steps it: what :func:`load_environments`
    returns, and what a process that shares the arrays (the trainer's workers) builds again
    with keyword arguments."""

    name: str
    views: np.ndarray          # (N, K, S, S, 3) uint8
    valid: np.ndarray          # (N, K) bool
    next_state: np.ndarray     # (N, 4)
    shortest_path: np.ndarray  # (N, N)
    targets: np.ndarray        # target states to draw from


def load_environments(paths, image_size: int = 64, targets=None) -> list[Environment]:
    """Read grid files into memory, resizing every view once to ``image_size``."""
    import cv2  # OpenCV: imported by the commands that step environments, not by every reader

    if not paths:
        raise GridnavError("no grid file given: pass at least one file written by render-scene or import-real")
    environments = []
    for index, path in enumerate(paths):
        grid = load_grid(local_copy(path), depth=False, segmentation=False)  # a URL: its cached copy, or read over HTTP
        if grid.num_states < 2:
            raise GridnavError(f"{path}: only {grid.num_states} state; navigation needs at least two")
        n, k = grid.valid.shape
        need = n * k * image_size * image_size * 3
        if need > 0.8 * available_memory():
            raise GridFileError(path, f"its views at {image_size}x{image_size} need {need / 2**30:.1f} GiB of memory, "
                                      f"more than is available", "pass a smaller --image-size")
        views = np.empty((n, k, image_size, image_size, 3), dtype=np.uint8)
        for s, v in np.ndindex(n, k):
            views[s, v] = cv2.resize(grid.rgb[s, v], (image_size, image_size), interpolation=cv2.INTER_AREA)
        fixed = targets is not None and targets[index] is not None
        chosen = np.asarray(targets[index], dtype=np.int64) if fixed else np.arange(n)
        if len(chosen) == 0 or chosen.min() < 0 or chosen.max() >= n:
            raise GridnavError(f"{path}: targets must be states in 0..{n - 1}, got {list(chosen)}")
        chosen = _reachable_targets(path, grid, chosen, fixed)
        environments.append(Environment(grid.env_name, views, grid.valid.copy(), grid.next_state.astype(np.int64),
                                         grid.shortest_path.astype(np.int32), chosen))
    return environments


def _reachable_targets(path, grid, chosen, fixed: bool) -> np.ndarray:
    """The content an episode needs, checked once with the file named: every state has a
    valid view, and the targets are those that some other state can reach."""

    viewless = np.flatnonzero(~grid.valid.any(axis=1))
    if len(viewless):
        raise GridFileError(path, f"{len(viewless)} states have no valid view (observations/valid is false for all "
                                  f"their views, e.g. state {viewless[0]})", f"run `gridnav validate {path}`")
    diagonal = np.diagonal(grid.shortest_path)
    if (diagonal != 0).any():
        raise GridFileError(path, "graph/shortest_path is not 0 on its diagonal", f"run `gridnav validate {path}`")
    reachable = (grid.shortest_path[:, chosen] > 0).any(axis=0)
    if not reachable.any():
        raise GridFileError(path, "no state can reach any target (graph/shortest_path holds no path of one action "
                                  "or more)", f"run `gridnav validate {path}`")
    if fixed and not reachable.all():
        raise GridnavError(f"{path}: no state can reach the target(s) {chosen[~reachable].tolist()}; choose others")
    return chosen[reachable]


def optimal_actions(env: Environment, states, targets) -> np.ndarray:
    """(..., 4) bool: the actions that take each of ``states`` one step closer to its target
    (the next-best actions of a shortest path), from the file's graph and shortest paths."""
    states, targets = np.asarray(states), np.asarray(targets)
    following = env.next_state[states]                                  # (..., 4), -1 where blocked
    distance = env.shortest_path[np.maximum(following, 0), targets[..., None]]
    now = env.shortest_path[states, targets][..., None]
    return (following >= 0) & (distance >= 0) & (distance == now - 1)
