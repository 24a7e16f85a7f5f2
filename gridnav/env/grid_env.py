"""``GridNavEnv``: target-driven navigation over one or several grid files (gymnasium API).

Spaces
    action : ``Discrete(4)`` in :data:`gridnav.data.schema.ACTION_NAMES` order
    observation : ``Dict(current=Box(0, 255, (S, S, 3), uint8), target=Box(...))``: a view of
        the current state, drawn at random among its valid views at every step (the paper's
        viewpoint noise), and view 0 of the target state.

Episodes
    ``reset`` picks an environment (uniformly, or ``options={"env_index": i}``), a target
    state (uniformly, from ``targets``, or ``options["target"]``) and a start state with a
    finite shortest path of at least one action to it (or ``options["start"]``), and of at
    most ``options["max_distance"]`` actions where that is given (a curriculum). The episode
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

from typing import ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from gridnav.data.schema import ACTION_NAMES
from gridnav.env.environments import load_environments
from gridnav.env.rewards import Rewards
from gridnav.errors import GridnavError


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
        limit = options.get("max_distance")
        if limit is not None and int(limit) < 1:
            raise GridnavError(f"max_distance must be at least 1 action, got {limit}")

        def starts_of(target):
            d = env.shortest_path[:, target]
            return np.flatnonzero((d > 0) & (d <= int(limit))) if limit is not None else np.flatnonzero(d > 0)

        if "target" in options:
            target = int(options["target"])
            starts = starts_of(target)
        else:
            for _ in range(1000):
                target = int(env.targets[rng.integers(len(env.targets))])
                starts = starts_of(target)  # a reachable target has starts at every distance up to its farthest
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

