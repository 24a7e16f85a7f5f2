"""``GridNavEnv``: target-driven navigation over one or several grid files (gymnasium API).

Spaces
    action : ``Discrete(4)`` in :data:`gridnav.schema.ACTION_NAMES` order
    observation : ``Dict(current=Box(0, 255, (S, S, 3), uint8), target=Box(...))``: a view of
        the current state, drawn at random among its valid views at every step (the paper's
        viewpoint noise), and view 0 of the target state.

Episodes
    ``reset`` picks an environment (uniformly, or ``options={"env_index": i}``), a target
    state (uniformly, from ``targets``, or ``options["target"]``) and a start state with a
    finite shortest path of at least one action to it (or ``options["start"]``). The episode
    *terminates* when the agent reaches the target state (cell and rotation) and is
    *truncated* after ``max_steps`` (t_lm) actions.

Reward, as in the paper: R = −p_stp·l − p_cr·n_cr + r_ter − p_ter, paid per step: −p_stp on
every step, −p_cr more on a blocked move (the agent stays), +r_ter on arrival, −p_ter on
truncation; optionally (not in the paper) potential-based shaping from the shortest path.
See :class:`Rewards` for the defaults.

``info``: ``env_index``, ``env_name``, ``collisions`` (so far), ``steps``, ``shortest_path``
(the start's distance to the target), ``state``, ``target``.

Files are loaded into memory once and their images resized once to ``image_size``; a step
is an array lookup.
"""

from dataclasses import dataclass
from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from .errors import GridnavError
from .rewards import Rewards
from .schema import ACTION_NAMES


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
    import cv2

    from .dataset import available_memory, load_grid
    from .errors import GridFileError
    from .remote import local_copy

    if not paths:
        raise GridnavError("no grid file given: pass at least one file written by render-scene or import-real")
    environments = []
    for index, path in enumerate(paths):
        grid = load_grid(local_copy(path), depth=False)  # a URL: its cached copy, or read over HTTP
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
    from .errors import GridFileError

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


class GridNavEnv(gymnasium.Env):
    """Navigation to a target view on grid environments (see the module docstring).

    paths : grid files; targets : optional, per file a list of target states (or None);
    environments : instead of paths, environments already loaded by :func:`load_environments`
    (the trainer loads them once and shares them between its worker processes)
    """

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, paths=None, *, image_size: int = 64, max_steps: int = 200, rewards: Rewards = Rewards(),
                 targets=None, environments=None):
        self.environments = environments if environments is not None else load_environments(paths, image_size,
                                                                                             targets)
        image_size = self.environments[0].views.shape[2]
        self.max_steps = int(max_steps)
        self.rewards = rewards
        box = spaces.Box(0, 255, (image_size, image_size, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict({"current": box, "target": box})
        self.action_space = spaces.Discrete(len(ACTION_NAMES))
        self._env = None

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        rng = self.np_random
        options = options or {}
        index = options.get("env_index")
        index = int(rng.integers(len(self.environments))) if index is None else int(index)
        if not 0 <= index < len(self.environments):
            raise GridnavError(f"env_index {index} is not in 0..{len(self.environments) - 1}")
        env = self.environments[index]
        if "target" in options:
            target = int(options["target"])
            starts = np.flatnonzero(env.shortest_path[:, target] > 0)
        else:
            for _ in range(1000):
                target = int(env.targets[rng.integers(len(env.targets))])
                starts = np.flatnonzero(env.shortest_path[:, target] > 0)
                if len(starts):
                    break
        if not len(starts):
            raise GridnavError(f"{env.name}: no start state can reach the target")
        start = int(starts[rng.integers(len(starts))]) if "start" not in options else int(options["start"])
        if env.shortest_path[start, target] <= 0:
            raise GridnavError(f"{env.name}: state {start} cannot reach target {target} (or is the target)")
        distance = env.shortest_path[:, target]
        self._distance = distance
        self._index, self._env = index, env
        self._target, self._state = target, start
        self._steps, self._collisions = 0, 0
        self._optimal = int(distance[self._state])
        return self._observation(), self._info()

    def step(self, action):
        if self._env is None:
            raise GridnavError("call reset() before step()")
        env, rewards = self._env, self.rewards
        nxt = int(env.next_state[self._state, int(action)])
        reward = -rewards.p_stp
        before = int(self._distance[self._state])
        if nxt < 0:
            self._collisions += 1
            reward -= rewards.p_cr
        else:
            self._state = nxt
        after = int(self._distance[self._state])
        if rewards.shaping and before >= 0 and after >= 0:  # a blocked move too: the potential of staying
            reward += rewards.shaping * (before - rewards.gamma * after)
        self._steps += 1
        terminated = self._state == self._target
        truncated = not terminated and self._steps >= self.max_steps
        if terminated:
            reward += rewards.r_ter
        elif truncated:
            reward -= rewards.p_ter
        return self._observation(), float(reward), terminated, truncated, self._info()

    def _observation(self):
        env = self._env
        valid = np.flatnonzero(env.valid[self._state])
        view = int(valid[self.np_random.integers(len(valid))])
        # copies: gymnasium requires that returned observations own their data
        return {"current": env.views[self._state, view].copy(), "target": env.views[self._target, 0].copy()}

    def _info(self):
        return {"env_index": self._index, "env_name": self._env.name, "collisions": self._collisions,
                "steps": self._steps, "shortest_path": self._optimal, "state": self._state, "target": self._target}


def __getattr__(name):
    """``GridVectorEnv`` (and ``resolve_device``) from :mod:`gridnav.vector_env`, imported on
    first use: it needs torch, which the data toolkit does not."""
    if name in ("GridVectorEnv", "resolve_device"):
        from . import vector_env

        return getattr(vector_env, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
