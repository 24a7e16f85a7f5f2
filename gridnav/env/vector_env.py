"""``GridVectorEnv``: B navigation episodes stepped at once with tensor operations, on any torch device.

The environment is a table lookup (``next_state``, ``shortest_path``, the views), so it can
live on the device of the network and step every episode in a few tensor operations:
views, valid-view tables, moves and distances are torch tensors on ``device``; a step
gathers the next states, the rewards and the next observations for all B episodes at once.
The episodes are :class:`gridnav.env.GridNavEnv`'s — the same start, target, reward,
termination, truncation and ``info`` (the tests check it step by step) — with gymnasium's
same-step autoreset: an episode that ends is restarted in the same call, its last
observation and info in ``infos["final_obs"]`` and ``infos["final_info"]``
(``infos["_final_info"]`` marks which). ``max_distance`` (an attribute, None by default) limits
how far from its target a new episode starts, as GridNavEnv's reset option of that name.

Views that would not fit in the device's memory stay in host memory (pinned for CUDA) and
the B current and target views are gathered there each step and copied over; on the host,
files larger than the memory available are refused by :func:`gridnav.env.load_environments`
with the memory they need. Randomness comes from one ``torch.Generator`` on the device,
seeded by ``reset(seed=...)``: runs are reproducible on one device, but the draws are not
GridNavEnv's.

Requires torch (``pip install 'gridnav[train]'``).
"""

from typing import ClassVar

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from gridnav.data.schema import ACTION_NAMES
from gridnav.env.environments import load_environments
from gridnav.env.rewards import Rewards
from gridnav.errors import GridnavError

#: info keys, as GridNavEnv's (but env_name: ``env.names[info["env_index"]]``)
INFO_KEYS = ("env_index", "collisions", "steps", "shortest_path", "state", "target")


def resolve_device(device) -> torch.device:
    """``cpu``, ``cuda`` (``cuda:N``) or ``auto`` (CUDA when available) as a torch.device; a
    CUDA device that is not there is refused with a clear message."""
    name = str(device)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        chosen = torch.device(name)
    except RuntimeError:
        raise GridnavError(f"--device {name}: not a device (cpu, cuda, cuda:N or auto)") from None
    if chosen.type == "cuda" and not torch.cuda.is_available():
        raise GridnavError(f"--device {name}: this torch has no CUDA device (torch {torch.__version__}, "
                           f"CUDA build: {torch.version.cuda or 'none'}); use --device cpu or auto")
    if chosen.type not in ("cpu", "cuda"):
        raise GridnavError(f"--device {name}: only cpu and cuda are supported")
    return chosen


class GridVectorEnv(gymnasium.vector.VectorEnv):
    """B episodes over one or several grid files, stepped as tensors on ``device`` (see the
    module docstring). Arguments as :class:`gridnav.env.GridNavEnv`'s, and ``num_envs`` (B),
    ``device`` (cpu, cuda or auto), ``views_on`` (``"device"``, ``"host"`` or ``"auto"``:
    the device when the views fit in 80% of its free memory)."""

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, paths=None, *, num_envs: int = 64, image_size: int = 64, max_steps: int = 200,
                 rewards: Rewards = Rewards(), targets=None, environments=None, device="cpu", views_on: str = "auto"):
        if num_envs < 1:
            raise GridnavError(f"num_envs must be at least 1, got {num_envs}")
        envs = environments if environments is not None else load_environments(paths, image_size, targets)
        self.environments = envs
        self.names = [e.name for e in envs]
        self.num_envs, self.max_steps, self.rewards = int(num_envs), int(max_steps), rewards
        self.device = resolve_device(device)
        dev = self.device
        sizes = np.array([len(e.views) for e in envs])
        k = max(e.views.shape[1] for e in envs)
        side = envs[0].views.shape[2]
        self.image_size = side
        views = np.zeros((sizes.sum(), k, side, side, 3), np.uint8)
        valid_index = np.zeros((sizes.sum(), k), np.int64)
        offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        for e, off in zip(envs, offsets):
            views[off:off + len(e.views), :e.views.shape[1]] = e.views
            for s, row in enumerate(e.valid):
                order = np.flatnonzero(row)
                valid_index[off + s, :len(order)] = order
        counts = np.concatenate([e.valid.sum(axis=1) for e in envs])
        self.views_on = self._placement(views.nbytes, views_on)
        self._k = k
        host = torch.from_numpy(views.reshape(len(views) * k, -1))  # one row a view: gathers are index_select
        if self.views_on == "device":
            self._views = host.to(dev)
        else:
            self._views = host.pin_memory() if dev.type == "cuda" else host
        self._valid_index = torch.from_numpy(valid_index).to(dev)
        self._counts = torch.from_numpy(counts.astype(np.int64)).to(dev)
        nxt = [np.where(e.next_state >= 0, e.next_state + off, -1) for e, off in zip(envs, offsets)]
        self._next = torch.from_numpy(np.concatenate(nxt).astype(np.int64)).to(dev)
        self._offset = torch.from_numpy(offsets.astype(np.int64)).to(dev)
        self._size = torch.from_numpy(sizes.astype(np.int64)).to(dev)
        bases = np.concatenate([[0], np.cumsum(sizes ** 2)[:-1]])
        self._dist = torch.from_numpy(np.concatenate([e.shortest_path.reshape(-1) for e in envs]).astype(np.int64)
                                      ).to(dev)
        self._dist_base = torch.from_numpy(bases.astype(np.int64)).to(dev)
        target_counts = np.array([len(e.targets) for e in envs])
        self._targets = torch.from_numpy(np.concatenate([e.targets for e in envs]).astype(np.int64)).to(dev)
        self._target_base = torch.from_numpy(np.concatenate([[0], np.cumsum(target_counts)[:-1]]).astype(np.int64)
                                             ).to(dev)
        self._target_count = torch.from_numpy(target_counts.astype(np.int64)).to(dev)
        self._generator = torch.Generator(device=dev)
        self._generator.manual_seed(int(torch.randint(2**62, (1,)).item()))
        box = spaces.Box(0, 255, (side, side, 3), dtype=np.uint8)
        self.single_observation_space = spaces.Dict({"current": box, "target": box})
        self.single_action_space = spaces.Discrete(len(ACTION_NAMES))
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        b = self.num_envs
        zeros = torch.zeros(b, dtype=torch.int64, device=dev)
        self._env, self._state, self._goal = zeros.clone(), zeros.clone(), zeros.clone()
        self._steps, self._collisions, self._optimal = zeros.clone(), zeros.clone(), zeros.clone()
        self._started = False
        #: None, or the farthest a new episode's start may be from its target, in actions: one
        #: limit, or one per environment (a curriculum; the trainer's curriculum_steps sets it)
        self.max_distance = None

    def _placement(self, nbytes: int, views_on: str) -> str:
        if views_on not in ("auto", "device", "host"):
            raise GridnavError(f"views_on must be auto, device or host, got {views_on!r}")
        if self.device.type != "cuda" or views_on == "host":
            return "host" if self.device.type == "cuda" else "device"
        free, _ = torch.cuda.mem_get_info(self.device)
        if nbytes <= 0.8 * free:
            return "device"
        if views_on == "device":
            raise GridnavError(f"the views need {nbytes / 2**30:.1f} GiB on {self.device}, which has "
                               f"{free / 2**30:.1f} GiB free; use views_on='host' or a smaller image size")
        return "host"

    # -- tables ------------------------------------------------------------------------------
    def _distance(self, env, state, target):
        """Shortest path from global ``state`` to global ``target`` in environment ``env``."""
        off, n = self._offset[env], self._size[env]
        return self._dist[self._dist_base[env] + (state - off) * n + (target - off)]

    def _uniform(self, high):
        """An integer in 0..high-1 for each entry of the tensor ``high``."""
        return (torch.rand(high.shape, generator=self._generator, device=self.device) * high).long().clamp_max(high - 1)

    def _near_start(self, env, goal):
        """A start for each row, uniform over the states of its environment 1..max_distance[env]
        actions from ``goal`` (global numbers)."""
        limit = torch.as_tensor(self.max_distance, dtype=torch.int64, device=self.device)
        if limit.numel() == 1:
            limit = limit.reshape(1).expand(len(self.environments))
        if limit.shape != (len(self.environments),) or (limit < 1).any():
            raise GridnavError(f"max_distance must be one limit of at least 1 action, or one per environment "
                               f"({len(self.environments)}), got {self.max_distance!r}")
        off, n = self._offset[env], self._size[env]
        local = torch.arange(int(n.max()), device=self.device)
        inside = local[None, :] < n[:, None]
        state = local[None, :].clamp_max(n[:, None] - 1)
        index = self._dist_base[env][:, None] + state * n[:, None] + (goal - off)[:, None]
        d = self._dist[index]
        ok = inside & (d > 0) & (d <= limit[env][:, None])
        if not ok.any(dim=1).all():
            raise GridnavError("no start state reaches the drawn target")
        return off + torch.multinomial(ok.float(), 1, generator=self._generator).squeeze(1)

    def _reset_rows(self, rows, env_index=None, start=None, target=None):
        b = len(rows)
        if b == 0:
            return
        if env_index is None:
            env = self._uniform(torch.full((b,), len(self.environments), device=self.device))
        else:
            env = torch.as_tensor(env_index, dtype=torch.int64, device=self.device).expand(b).clone()
            if ((env < 0) | (env >= len(self.environments))).any():
                raise GridnavError(f"env_index must be in 0..{len(self.environments) - 1}")
        off = self._offset[env]
        if target is None:
            goal = off + self._targets[self._target_base[env] + self._uniform(self._target_count[env])]
        else:
            goal = off + torch.as_tensor(target, dtype=torch.int64, device=self.device).expand(b)
        if start is None and self.max_distance is not None:
            begin = self._near_start(env, goal)
        elif start is None:
            begin = off + self._uniform(self._size[env])
            for _ in range(10_000):  # uniform over the states that reach the target: rejection
                bad = self._distance(env, begin, goal) <= 0
                if not bad.any():
                    break
                begin = torch.where(bad, off + self._uniform(self._size[env]), begin)
            else:
                raise GridnavError("no start state reaches the drawn target")
        else:
            begin = off + torch.as_tensor(start, dtype=torch.int64, device=self.device).expand(b)
        optimal = self._distance(env, begin, goal)
        if (optimal <= 0).any():
            raise GridnavError("a start state cannot reach its target (or is the target)")
        self._env[rows], self._state[rows], self._goal[rows] = env, begin, goal
        self._steps[rows], self._collisions[rows], self._optimal[rows] = 0, 0, optimal

    def _observe(self):
        view = self._valid_index[self._state, self._uniform(self._counts[self._state])]
        rows, goals = self._state * self._k + view, self._goal * self._k  # view 0 of the target
        shape = (self.num_envs, self.image_size, self.image_size, 3)
        if self.views_on == "device":
            return {"current": self._views.index_select(0, rows).view(shape),
                    "target": self._views.index_select(0, goals).view(shape)}
        current, target = self._views.index_select(0, rows.cpu()), self._views.index_select(0, goals.cpu())
        if self.device.type == "cuda":
            current, target = current.pin_memory(), target.pin_memory()
        return {"current": current.to(self.device, non_blocking=True).view(shape),
                "target": target.to(self.device, non_blocking=True).view(shape)}

    def optimal_actions(self):
        """(B, 4) bool: the actions that take each episode one step closer to its target (the
        next-best actions, as :func:`gridnav.env.optimal_actions`)."""
        following = self._next[self._state]
        env, goal = self._env[:, None].expand(-1, 4), self._goal[:, None].expand(-1, 4)
        stay = torch.where(following >= 0, following, self._state[:, None])  # a blocked move: any state of the room
        distance = self._distance(env, stay, goal)
        now = self._distance(self._env, self._state, self._goal)[:, None]
        return (following >= 0) & (distance >= 0) & (distance == now - 1)

    def _info(self):
        off = self._offset[self._env]
        return {"env_index": self._env.clone(), "collisions": self._collisions.clone(), "steps": self._steps.clone(),
                "shortest_path": self._optimal.clone(), "state": self._state - off, "target": self._goal - off}

    # -- gymnasium ---------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        """Start all B episodes. ``options``: ``env_index``, ``start``, ``target`` (local state
        numbers), each a number or a sequence of B, as GridNavEnv's options."""
        if seed is not None:
            self._generator.manual_seed(int(seed))
        options = options or {}
        rows = torch.arange(self.num_envs, device=self.device)
        self._reset_rows(rows, env_index=options.get("env_index"), start=options.get("start"),
                         target=options.get("target"))
        self._started = True
        return self._observe(), self._info()

    def step(self, actions):
        if not self._started:
            raise GridnavError("call reset() before step()")
        action = torch.as_tensor(np.asarray(actions) if not torch.is_tensor(actions) else actions,
                                 dtype=torch.int64, device=self.device).reshape(self.num_envs)
        if ((action < 0) | (action >= len(ACTION_NAMES))).any():
            raise GridnavError(f"actions must be in 0..{len(ACTION_NAMES) - 1}")
        rewards = self.rewards
        following = self._next[self._state, action]
        blocked = following < 0
        before = self._distance(self._env, self._state, self._goal)
        self._state = torch.where(blocked, self._state, following)
        after = self._distance(self._env, self._state, self._goal)
        reward = torch.full((self.num_envs,), -rewards.p_stp, dtype=torch.float32, device=self.device)
        reward -= rewards.p_cr * blocked
        if rewards.shaping:
            shaped = rewards.shaping * (before - rewards.gamma * after)
            reward += torch.where((before >= 0) & (after >= 0), shaped, torch.zeros_like(shaped)).float()
        self._steps += 1
        self._collisions += blocked
        terminated = self._state == self._goal
        truncated = ~terminated & (self._steps >= self.max_steps)
        reward += rewards.r_ter * terminated - rewards.p_ter * truncated
        done = terminated | truncated
        infos = {}
        if done.any():
            final_info = self._info()
            final_current = self._observe()["current"]
            rows = torch.nonzero(done).squeeze(1)
            self._reset_rows(rows)
            infos["final_info"], infos["_final_info"] = final_info, done
            infos["final_obs"] = {"current": final_current}
        observation = self._observe()
        infos.update(self._info())
        return observation, reward, terminated, truncated, infos

    def close(self, **kwargs):
        self._started = False
