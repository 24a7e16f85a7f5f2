"""A3C's hogwild workers (``--algo a3c``, the paper's method): processes that act and learn
on one shared model.

The main process (:func:`merlin.trainer.train`) loads the environments once into shared
memory, builds the shared model and a shared optimiser (:mod:`merlin.learner`, its statistics
in shared memory too), and starts ``workers`` processes (:class:`Workers`). Each
:func:`worker`, on one torch thread, repeats: act for ``t_max`` steps of ``envs_per_worker``
lockstep episodes (:func:`collect`), compute n-step returns (bootstrapped from the value
unless the episode ended at the target) and the loss, clip the gradient norm, and apply its
gradients to the shared model without locks (hogwild; :func:`merlin.learner.apply_update`).
Workers are split equally across environments; a worker with several environments takes
them in turn, an episode each (:func:`worker_environments`). What they report (finished
episodes, loss sums, errors) goes to the main process through one queue.
"""

import os

import numpy as np
import torch
from torch import multiprocessing as mp

from gridnav.env import Environment, GridNavEnv, optimal_actions
from gridnav.errors import GridnavError, one_line

from .config import TrainConfig
from .learner import (
    LossSums,
    actor_critic_loss,
    apply_update,
    curriculum_limits,
    episode_record,
    farthest_distances,
    n_step_returns,
)
from .models import images


def worker_environments(rank: int, workers: int, n_envs: int) -> list[int]:
    """The environments of one worker: an equal share (workers >= envs) or a round-robin set."""
    if workers >= n_envs:
        return [rank % n_envs]
    return list(range(rank, n_envs, workers))


class Rollout:
    """One rollout of ``t_max`` lockstep steps of ``m`` episodes: the buffers, allocated once
    per worker and refilled by :func:`collect` for every update."""

    def __init__(self, t_max: int, m: int, image_shape: tuple):
        self.currents = np.empty((t_max, m) + tuple(image_shape), dtype=np.uint8)
        # each episode's target view once (at most m at the start and one per step and slot after
        # an episode ends), and per sample the index of its target among them
        self.targets = np.empty(((t_max + 1) * m,) + tuple(image_shape), dtype=np.uint8)
        self.target_index = np.zeros((t_max, m), dtype=np.int64)
        self.n_targets = 0
        self.actions = np.empty((t_max, m), dtype=np.int64)
        self.rooms = np.empty((t_max, m), dtype=np.int64)
        self.optimal = np.zeros((t_max, m, 4), dtype=bool)   # next-best actions (aux_actions)
        self.rewards = np.zeros((t_max, m))
        self.terminated = np.zeros((t_max, m), dtype=bool)
        self.truncated = np.zeros((t_max, m), dtype=bool)
        self.truncated_value = np.zeros((t_max, m))            # V(s_end) where an episode was truncated
        self.bootstrap = np.zeros(m)                           # V(s_T) after the last step

    def returns(self, gamma: float) -> torch.Tensor:
        """The (t_max·m,) n-step returns of the rollout."""
        return torch.from_numpy(n_step_returns(self.rewards, self.terminated, self.truncated, self.bootstrap,
                                               self.truncated_value, gamma).reshape(-1)).float()

    def add_target(self, view) -> int:
        """Keep an episode's target view; returns its index for :attr:`target_index`."""
        self.targets[self.n_targets] = view
        self.n_targets += 1
        return self.n_targets - 1

    def batch(self, gamma: float) -> tuple:
        """(current, target, actions, rooms, returns, optimal, target_index): the arguments of
        :func:`actor_critic_loss`, ``target`` holding each episode's target once."""
        shape = (-1,) + self.currents.shape[2:]
        return (images(self.currents.reshape(shape)), images(self.targets[:self.n_targets]),
                torch.from_numpy(self.actions.reshape(-1)), torch.from_numpy(self.rooms.reshape(-1)),
                self.returns(gamma), torch.from_numpy(self.optimal.reshape(-1, 4)),
                torch.from_numpy(self.target_index.reshape(-1)))


class Episodes:
    """The ``m`` lockstep episodes of a worker: their environments, current observations and
    infos, and how to start the next episode of a slot. ``limits``: None, or a function that
    gives the curriculum's per-environment distance limits of the moment (or None)."""

    def __init__(self, slots, mine, rng, limits=None):
        self.slots, self.mine, self.rng, self.limits = slots, mine, rng, limits
        self.counts = [0] * len(slots)
        self.observations, self.infos = map(list, zip(*(self.start(j) for j in range(len(slots)))))

    def start(self, j):
        """A new episode in slot ``j``: the worker's environments in turn, an episode each."""
        room = self.mine[(j + self.counts[j]) % len(self.mine)]
        options = {"env_index": room}
        limits = self.limits() if self.limits else None
        if limits is not None:
            options["max_distance"] = limits[room]
        return self.slots[j].reset(seed=int(self.rng.integers(2**31)), options=options)


def collect(model, episodes: Episodes, rollout: Rollout, environments, with_optimal: bool) -> list:
    """Fill ``rollout`` with ``t_max`` lockstep steps of every episode, without gradients; the
    targets are encoded once a rollout (and for a new episode), with the weights of the
    moment. An episode that ends is restarted in its slot. Returns the finished episodes as
    (room, result) pairs."""
    r, obs, infos = rollout, episodes.observations, episodes.infos
    r.rewards.fill(0)
    r.terminated.fill(False)
    r.truncated.fill(False)
    r.truncated_value.fill(0)
    r.n_targets = 0
    slot_target = [r.add_target(o["target"]) for o in obs]
    finished = []
    with torch.no_grad():
        codes = model.encode_target(images(r.targets[:len(obs)]))
        for t in range(len(r.actions)):
            r.target_index[t] = slot_target
            for j, o in enumerate(obs):
                r.currents[t, j] = o["current"]
                r.rooms[t, j] = infos[j]["env_index"]
                if with_optimal:
                    r.optimal[t, j] = optimal_actions(environments[r.rooms[t, j]], infos[j]["state"],
                                                      infos[j]["target"])
            room = torch.from_numpy(r.rooms[t])
            out = model(images(r.currents[t]), env_index=room, target_code=codes, act_only=True)
            r.actions[t] = torch.multinomial(out["policy"], 1).squeeze(1).numpy()
            for j, env in enumerate(episodes.slots):
                o, reward, term, trunc, info = env.step(int(r.actions[t, j]))
                r.rewards[t, j], r.terminated[t, j], r.truncated[t, j] = reward, term, trunc
                obs[j], infos[j] = o, info
                if trunc:  # the episode did not end at a target: bootstrap from its last state
                    r.truncated_value[t, j] = float(model(images(o["current"][None]), env_index=room[j:j + 1],
                                                          target_code=codes[j:j + 1], act_only=True)["value"][0])
                if term or trunc:
                    finished.append(episode_record(r.rooms[t, j], term, info["steps"], info["collisions"],
                                                   info["shortest_path"]))
                    episodes.counts[j] += 1
                    obs[j], infos[j] = episodes.start(j)
                    slot_target[j] = r.add_target(obs[j]["target"])
                    codes[j] = model.encode_target(images(obs[j]["target"][None]))[0]
        r.bootstrap[:] = model(images(np.stack([o["current"] for o in obs])),
                               env_index=torch.tensor([i["env_index"] for i in infos]), target_code=codes,
                               act_only=True)["value"]
    return finished


def worker(rank, config_dict, payload, model, optimizer, counter, updates, stop, queue, parent=None, lr_scale=None):
    """One A3C worker: acts and learns on the shared ``model`` (hogwild: its gradients are
    this process's own, the weights and the optimiser statistics are shared). It steps
    ``envs_per_worker`` episodes in lockstep and learns from all their n-step rollouts at once.
    ``parent``: the main process's pid, given by it: a worker that is still starting when the
    main process is killed outright would otherwise take its new parent (init) for it.
    ``lr_scale``: a shared factor on the learning rate, set by the main process (finish_steps)."""
    torch.set_num_threads(1)
    config = TrainConfig(**config_dict)
    torch.manual_seed(config.seed * 1009 + rank)
    environments = [Environment(name, *(t.numpy() for t in tensors)) for name, tensors in payload]
    slots = [GridNavEnv(environments=environments, max_steps=config.max_steps, rewards=config.rewards())
             for _ in range(config.envs_per_worker)]
    farthest = farthest_distances(environments)
    episodes = Episodes(slots, worker_environments(rank, config.workers, len(environments)),
                        np.random.default_rng([config.seed, rank]),
                        limits=lambda: curriculum_limits(config, counter.value, farthest))
    rollout = Rollout(config.t_max, len(slots), episodes.observations[0]["current"].shape)
    sums = LossSums(len(environments))
    parent = parent or os.getppid()  # when the main process is killed outright, the worker is re-parented: stop
    try:
        while not stop.is_set() and counter.value < config.steps and os.getppid() == parent:
            # 1. rollout
            finished = collect(model, episodes, rollout, environments, config.aux_actions > 0 or config.imitation > 0)
            with counter.get_lock():
                counter.value += rollout.actions.size
                step = counter.value
            # 2. returns and losses, on the rollout again, with gradients (the target branch included)
            loss, terms = actor_critic_loss(model, config, *rollout.batch(config.gamma))
            # 3. step: clip the gradient norm, update the shared weights with the shared statistics
            lr = apply_update(model, optimizer, config, loss, step,
                              1.0 if lr_scale is None else lr_scale.get_obj().value)
            with updates.get_lock():
                updates.value += 1
            # 4. log, per environment
            sums.add(torch.from_numpy(rollout.rooms), terms)
            if sums.due:
                for report in sums.reports(lr):
                    queue.put(report)
            for room_id, result in finished:
                queue.put(("episode", room_id, dict(result, step=step)))
    except KeyboardInterrupt:
        pass
    except Exception as error:  # reported by the main process as one line, not a worker traceback
        queue.put(("error", rank, f"{type(error).__name__}: {one_line(error)[:300]}"))
    finally:
        if os.getppid() != parent:  # nobody reads the queue any more: exit without flushing it (it would block)
            queue.cancel_join_thread()
        else:
            queue.put(("done", rank, None))


class Workers:
    """A3C: the hogwild worker processes, and the stream of what they report."""

    def __init__(self, config, payload, model, optimizer, start_step, start_updates):
        context = mp.get_context("spawn")
        self.config = config
        self.counter = context.Value("q", start_step)
        self.done_updates = context.Value("q", start_updates)  # optimiser steps, all workers together
        self.lr_scale = context.Value("d", 1.0)  # the finishing phase's factor on the learning rate
        self._stop = context.Event()
        self.queue = context.Queue()
        self.processes = [context.Process(target=worker, daemon=True,
                                          args=(rank, config.to_dict(), payload, model, optimizer, self.counter,
                                                self.done_updates, self._stop, self.queue, os.getpid(),
                                                self.lr_scale))
                          for rank in range(config.workers)]

    # read without taking the counters' locks: a main process killed outright while holding one
    # would leave the workers waiting for it forever instead of noticing that it died
    @property
    def step(self) -> int:
        return self.counter.get_obj().value

    @property
    def updates(self) -> int:
        return self.done_updates.get_obj().value

    def start(self):
        for p in self.processes:
            p.start()

    def reports(self):
        """("episode" | "losses" | "done", worker or room, data) until every worker is done."""
        alive = len(self.processes)
        while alive:
            try:
                kind, env, data = self.queue.get(timeout=1.0)
            except Exception:  # queue.Empty: check that the workers live
                if not any(p.is_alive() for p in self.processes):
                    raise GridnavError("the training workers stopped unexpectedly (see the messages above)") from None
                continue
            if kind == "error":
                raise GridnavError(f"training worker {env} failed: {data}")
            if kind == "done":
                alive -= 1
            yield kind, env, data

    def stop(self):
        self._stop.set()

    def scale_lr(self, factor: float):
        self.lr_scale.get_obj().value = float(factor)

    def close(self):
        self._stop.set()
        for p in self.processes:
            p.join(timeout=30)
            if p.is_alive():
                p.terminate()
