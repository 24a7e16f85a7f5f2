"""Multi-process A3C training of MERLIN and the Zhu et al. 2017 baseline on grid files.

The main process loads the environments once into shared memory, builds the shared model
and a shared optimiser (its statistics in shared memory too), and starts ``workers``
processes. Each worker, on one torch thread, repeats: copy the shared weights, act for
``t_max`` steps, compute n-step returns (bootstrapped from the value unless the episode
ended at the target), the losses, clip the gradient norm, and apply its gradients to the
shared model without locks (hogwild). Workers are split equally across environments; a
worker with several environments takes them in turn, an episode each. The main process
gathers episode results, writes metrics and checkpoints, shows progress, and detects
convergence: the first step at which every environment's success rate over its last
``window`` episodes is at least ``converged_at``. With ``eval_every`` it also evaluates a
snapshot of the weights on fresh episodes without learning (``RUN/evaluations.csv``), and
with ``converge_on = "evaluation"`` convergence is judged on those instead: the training
episodes' weights learn on the very episode they act in, which overstates the policy.
"""

import contextlib
import csv
import json
import math
import os
import shutil
import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from torch import multiprocessing as mp

from gridnav.errors import GridnavError, one_line

from .checkpoint import CHECKPOINT, checkpoint_bytes, load_checkpoint, restore_model
from .config import TrainConfig, saved_config
from .learner import _fresh_stats, a3c_loss, learning_rate, n_step_returns
from .models import build_model, images
from .sync import Synchronous, start_distributed, world

METRICS_COLUMNS = ("step", "updates", "env", "env_name", "episodes", "rolling_success", "rolling_length", "rc_accuracy",
                   "policy_loss", "value_loss", "entropy", "rc_loss", "action_loss", "lr", "steps_per_s")


# ---------------------------------------------------------------- pieces


class _SharedStatistics:
    """Optimiser state created at once and moved to shared memory, for all workers to update."""

    def init_shared_state(self):
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                if not state:
                    state["step"] = torch.zeros(())
                    for name in self._buffers:
                        state[name] = torch.zeros_like(p.data)
        self.share_memory()

    def share_memory(self):
        for group in self.param_groups:
            for p in group["params"]:
                for value in self.state[p].values():
                    if torch.is_tensor(value):
                        value.share_memory_()


class SharedRMSprop(_SharedStatistics, torch.optim.RMSprop):
    _buffers = ("square_avg",)


class SharedAdam(_SharedStatistics, torch.optim.Adam):
    _buffers = ("exp_avg", "exp_avg_sq")


def build_optimizer(config: TrainConfig, model):
    if config.optimizer == "adam":
        optimizer = SharedAdam(model.parameters(), lr=config.lr, foreach=True)
    else:
        optimizer = SharedRMSprop(model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha, eps=config.rmsprop_eps,
                                  foreach=True)
    optimizer.init_shared_state()
    return optimizer


def restore_optimizer(optimizer, state: dict, path=CHECKPOINT):
    """Load saved optimiser statistics and put them back in shared memory."""
    params = sum(len(group["params"]) for group in optimizer.param_groups)
    if len(state.get("state", {})) != params:
        raise GridnavError(f"{path}: the saved optimiser state holds statistics for {len(state.get('state', {}))} "
                           f"of the model's {params} parameters; the checkpoint is damaged")
    try:
        optimizer.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError, TypeError) as error:
        raise GridnavError(f"{path}: the saved optimiser state does not fit the model "
                           f"({one_line(error)[:200]})") from None
    optimizer.share_memory()


def worker_environments(rank: int, workers: int, n_envs: int) -> list[int]:
    """The environments of one worker: an equal share (workers >= envs) or a round-robin set."""
    if workers >= n_envs:
        return [rank % n_envs]
    return list(range(rank, n_envs, workers))


# ---------------------------------------------------------------- the worker

class Rollout:
    """One rollout of ``t_max`` lockstep steps of ``m`` episodes: the buffers, allocated once
    per worker and refilled by :func:`collect` for every update."""

    def __init__(self, t_max: int, m: int, image_shape: tuple):
        self.currents = np.empty((t_max, m) + tuple(image_shape), dtype=np.uint8)
        self.targets = np.empty_like(self.currents)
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

    def batch(self, gamma: float) -> tuple:
        """(current, target, actions, rooms, returns, optimal): the arguments of :func:`a3c_loss`."""
        shape = (-1,) + self.currents.shape[2:]
        return (images(self.currents.reshape(shape)), images(self.targets.reshape(shape)),
                torch.from_numpy(self.actions.reshape(-1)), torch.from_numpy(self.rooms.reshape(-1)),
                self.returns(gamma), torch.from_numpy(self.optimal.reshape(-1, 4)))


class Episodes:
    """The ``m`` lockstep episodes of a worker: their environments, current observations and
    infos, and how to start the next episode of a slot."""

    def __init__(self, slots, mine, rng):
        self.slots, self.mine, self.rng = slots, mine, rng
        self.counts = [0] * len(slots)
        self.observations, self.infos = map(list, zip(*(self.start(j) for j in range(len(slots)))))

    def start(self, j):
        """A new episode in slot ``j``: the worker's environments in turn, an episode each."""
        return self.slots[j].reset(seed=int(self.rng.integers(2**31)),
                                   options={"env_index": self.mine[(j + self.counts[j]) % len(self.mine)]})


def collect(model, episodes: Episodes, rollout: Rollout, environments, with_optimal: bool) -> list:
    """Fill ``rollout`` with ``t_max`` lockstep steps of every episode, without gradients; the
    targets are encoded once a rollout (and for a new episode), with the weights of the
    moment. An episode that ends is restarted in its slot. Returns the finished episodes as
    (room, result) pairs."""
    from gridnav.env import optimal_actions

    r, obs, infos = rollout, episodes.observations, episodes.infos
    r.rewards.fill(0)
    r.terminated.fill(False)
    r.truncated.fill(False)
    r.truncated_value.fill(0)
    finished = []
    with torch.no_grad():
        codes = model.encode_target(images(np.stack([o["target"] for o in obs])))
        for t in range(len(r.actions)):
            for j, o in enumerate(obs):
                r.currents[t, j], r.targets[t, j] = o["current"], o["target"]
                r.rooms[t, j] = infos[j]["env_index"]
                if with_optimal:
                    r.optimal[t, j] = optimal_actions(environments[r.rooms[t, j]], infos[j]["state"],
                                                      infos[j]["target"])
            room = torch.from_numpy(r.rooms[t])
            out = model(images(r.currents[t]), env_index=room, target_code=codes)
            r.actions[t] = torch.multinomial(out["policy"], 1).squeeze(1).numpy()
            for j, env in enumerate(episodes.slots):
                o, reward, term, trunc, info = env.step(int(r.actions[t, j]))
                r.rewards[t, j], r.terminated[t, j], r.truncated[t, j] = reward, term, trunc
                obs[j], infos[j] = o, info
                if trunc:  # the episode did not end at a target: bootstrap from its last state
                    r.truncated_value[t, j] = float(model(images(o["current"][None]), env_index=room[j:j + 1],
                                                          target_code=codes[j:j + 1])["value"][0])
                if term or trunc:
                    finished.append((int(r.rooms[t, j]), {"success": bool(term), "length": info["steps"],
                                                          "collisions": info["collisions"],
                                                          "shortest_path": info["shortest_path"]}))
                    episodes.counts[j] += 1
                    obs[j], infos[j] = episodes.start(j)
                    codes[j] = model.encode_target(images(obs[j]["target"][None]))[0]
        r.bootstrap[:] = model(images(np.stack([o["current"] for o in obs])),
                               env_index=torch.tensor([i["env_index"] for i in infos]), target_code=codes)["value"]
    return finished


def _worker(rank, config_dict, payload, model, optimizer, counter, updates, stop, queue, parent=None, lr_scale=None):
    """One A3C worker: acts and learns on the shared ``model`` (hogwild: its gradients are
    this process's own, the weights and the optimiser statistics are shared). It steps
    ``envs_per_worker`` episodes in lockstep and learns from all their n-step rollouts at once.
    ``parent``: the main process's pid, given by it: a worker that is still starting when the
    main process is killed outright would otherwise take its new parent (init) for it.
    ``lr_scale``: a shared factor on the learning rate, set by the main process (finish_steps)."""
    from gridnav.env import Environment, GridNavEnv

    torch.set_num_threads(1)
    config = TrainConfig(**config_dict)
    torch.manual_seed(config.seed * 1009 + rank)
    environments = [Environment(name, *(t.numpy() for t in tensors)) for name, tensors in payload]
    slots = [GridNavEnv(environments=environments, max_steps=config.max_steps, rewards=config.rewards())
             for _ in range(config.envs_per_worker)]
    episodes = Episodes(slots, worker_environments(rank, config.workers, len(environments)),
                         np.random.default_rng([config.seed, rank]))
    rollout = Rollout(config.t_max, len(slots), episodes.observations[0]["current"].shape)
    stats = _fresh_stats(len(environments))
    parent = parent or os.getppid()  # when the main process is killed outright, the worker is re-parented: stop
    try:
        while not stop.is_set() and counter.value < config.steps and os.getppid() == parent:
            # 1. rollout
            finished = collect(model, episodes, rollout, environments, config.aux_actions > 0)
            with counter.get_lock():
                counter.value += rollout.actions.size
                step = counter.value
            # 2. returns and losses, on the rollout again, with gradients (the target branch included)
            loss, terms = a3c_loss(model, config, *rollout.batch(config.gamma))
            # 3. step: clip the gradient norm, update the shared weights with the shared statistics
            optimizer.zero_grad(set_to_none=False)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
            lr = learning_rate(config, step) * (1.0 if lr_scale is None else lr_scale.get_obj().value)
            for group in optimizer.param_groups:
                group["lr"] = lr
            optimizer.step()
            with updates.get_lock():
                updates.value += 1
            # 4. log, per environment
            rooms_flat = rollout.rooms.reshape(-1)
            for name, values in terms.items():
                stats[name] += np.bincount(rooms_flat, weights=values.detach().numpy(), minlength=len(environments))
            stats["samples"] += np.bincount(rooms_flat, minlength=len(environments))
            stats["updates"] += 1
            if stats["updates"] >= 20:
                for e in np.flatnonzero(stats["samples"]):
                    queue.put(("losses", int(e), {name: float(stats[name][e]) for name in stats if name != "updates"}
                               | {"lr": lr}))
                stats = _fresh_stats(len(environments))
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


# ---------------------------------------------------------------- the main process

class _Tracker:
    """Per-environment rolling episode statistics, losses, and convergence."""

    def __init__(self, names, window, threshold, history=None, by_episodes=True):
        self.by_episodes = by_episodes  # convergence from the training episodes (else from frozen evaluations)
        self.names = names
        self.window = window
        self.threshold = threshold
        self.episodes = [0] * len(names)
        self.recent = [deque(maxlen=window) for _ in names]
        self.losses = [dict() for _ in names]
        self.converged = None
        if history:
            self.episodes = list(history["episodes"])
            for recent, items in zip(self.recent, history["recent"]):
                recent.extend(tuple(item) for item in items)
            self.converged = history.get("converged")

    def episode(self, env, result):
        self.episodes[env] += 1
        self.recent[env].append((int(result["success"]), int(result["length"])))
        if self.converged is None and self.by_episodes and all(len(r) >= self.window for r in self.recent) and \
                all(self.success(e) >= self.threshold for e in range(len(self.names))):
            self.converged = {"step": int(result["step"]), "episodes": int(sum(self.episodes)),
                              "episodes_per_env": list(self.episodes)}

    def success(self, env) -> float:
        r = self.recent[env]
        return sum(s for s, _ in r) / len(r) if r else 0.0

    def length(self, env) -> float:
        r = self.recent[env]
        return sum(n for _, n in r) / len(r) if r else float("nan")

    def add_losses(self, env, stats):
        total = self.losses[env]
        for key, value in stats.items():
            total[key] = total.get(key, 0) + value if key != "lr" else value

    def rows(self, step, rate, updates=0):
        rows = []
        for e, name in enumerate(self.names):
            loss = self.losses[e]
            samples = loss.get("samples", 0)

            def mean(key, loss=loss, samples=samples):  # per sample, over the interval; NaN where nothing was learnt
                return loss.get(key, 0.0) / samples if samples else float("nan")

            rows.append({"step": step, "updates": updates, "env": e, "env_name": name, "episodes": self.episodes[e],
                         "rolling_success": round(self.success(e), 4), "rolling_length": round(self.length(e), 2),
                         "rc_accuracy": mean("rc_correct"), "policy_loss": mean("policy_loss"),
                         "value_loss": mean("value_loss"), "entropy": mean("entropy"), "rc_loss": mean("rc_loss"),
                         "action_loss": mean("action_loss"), "lr": loss.get("lr", float("nan")),
                         "steps_per_s": round(rate, 1)})
        self.losses = [dict() for _ in self.names]
        return rows

    def history(self) -> dict:
        return {"episodes": list(self.episodes), "recent": [[list(item) for item in r] for r in self.recent],
                "converged": self.converged}


def _save_checkpoint(run: Path, model, optimizer, config, step, tracker, updates=0, seconds=None):
    """The checkpoint, written atomically (the metrics rows after its step are dropped on resume).
    ``seconds``: the training time of the run so far, every resumed part together (None when a
    checkpoint it was resumed from did not record it)."""
    from gridnav.outputs import atomic_output, check_free_space

    path = run / CHECKPOINT
    check_free_space(path, checkpoint_bytes(model), "the checkpoint")
    with atomic_output(path) as tmp:
        try:
            torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(),
                        "config": config.to_dict(), "step": int(step), "updates": int(updates),
                        "seconds": seconds, "history": tracker.history()}, tmp)
        except RuntimeError as error:  # torch's writer reports a full disk this way
            raise GridnavError(f"{path}: cannot write the checkpoint ({one_line(error)[-160:]}); "
                               f"check the free space of {run}") from None







def train(config: TrainConfig, run, *, resume: bool = False, progress: bool | None = None, echo=print,
          device="cpu") -> dict:
    """Train into the run folder ``run``; returns the run summary (also in ``RUN/summary.json``).
    ``device``: cpu, cuda or auto; A3C's hogwild workers run on the CPU, ``algo = "a2c"``
    (:mod:`merlin.sync`) on any device."""
    from gridnav.env import resolve_device
    from gridnav.outputs import check_writable, os_problem

    config.check()
    if config.algo == "a3c":
        if str(device) not in ("cpu", "auto"):
            raise GridnavError(f"--device {device}: A3C's hogwild worker processes share weights in CPU memory; "
                               f"train on a GPU with --algo a2c (the synchronous learner)")
        device = torch.device("cpu")
    else:
        device = resolve_device(device)

    rank, size, _ = world()
    if size > 1:
        if config.algo != "a2c":
            raise GridnavError(f"torchrun started {size} processes: data-parallel training is the synchronous "
                               f"learner's; pass --algo a2c")
        device = start_distributed(device)
        if rank != 0:  # rank 0 owns the run folder: its lock, metrics, checkpoints and summary
            return _follow(config, Path(run), resume, device)
    run = Path(run)
    if run.exists() and not run.is_dir():
        raise GridnavError(f"{run}: is a file, not a run folder; pass another --out")
    created = not run.exists()
    try:
        run.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise GridnavError(f"{run}: cannot create the run folder ({os_problem(error)}); pass another --out") from None
    try:
        check_writable(run)
        with RunLock(run):
            return _train(config, run, resume, progress, echo, device)
    except BaseException:
        if created and not (run / CHECKPOINT).exists():  # refused before any step: leave nothing behind
            for name in (".lock", "config.json", "metrics.csv"):
                (run / name).unlink(missing_ok=True)
            shutil.rmtree(run / "tensorboard", ignore_errors=True)
            with contextlib.suppress(OSError):
                run.rmdir()
        raise


class RunLock:
    """An exclusive lock on a run folder for as long as a training writes it (``RUN/.lock``,
    which names the process). The kernel releases it when the process ends, however it ends."""

    def __init__(self, run: Path):
        self.path = Path(run) / ".lock"
        self._fd = None

    def __enter__(self):
        import fcntl

        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(self._fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
            os.close(self._fd)
            raise GridnavError(f"{self.path.parent}: a training is already writing this run folder ({holder}); "
                               f"wait for it to end, or pass another --out") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"process {os.getpid()} on {os.uname().nodename}".encode(), 0)
        return self

    def __exit__(self, *exc):
        os.close(self._fd)


def _check_resume(run: Path, config: TrainConfig, checkpoint: dict):
    """A resumed run keeps what its weights were shaped by and its environments."""
    saved = saved_config(checkpoint["config"], str(run / CHECKPOINT))
    if len(config.data) != len(saved.data):
        raise GridnavError(f"{run}: the run was trained on {len(saved.data)} environments but {len(config.data)} "
                           f"--data files were given; resume with the same files, in the same order")
    changed = [name for name in ("model", "image_size", "feature_dim", "hidden", "experts", "zhu_heads", "zhu_width",
                                 "zhu_norm", "zhu_room_classifier") if getattr(config, name) != getattr(saved, name)]
    if (config.aux_actions > 0) != (saved.aux_actions > 0):  # the action predictor's weights exist or not
        changed.append("aux_actions between 0 and more")
    if changed:
        raise GridnavError(f"{run}: --resume cannot change {', '.join(changed)} (the saved weights have their "
                           f"shape); start a new run with --out instead")


def _metrics_up_to(path: Path, step: int, columns_now=None):
    """Drop the metrics rows after ``step``: a run killed while saving its checkpoint wrote rows
    the checkpoint does not hold, and the resumed run writes them again (the step column stays
    monotonic). A file of an older gridnav gets today's columns (blank where it had none).
    Rewritten atomically. Returns the step of the last row kept (None: none)."""
    from gridnav.outputs import atomic_output

    if not path.is_file():
        return None
    with open(path, newline="") as stream:
        reader = csv.DictReader(stream)
        rows = list(reader)
        columns = tuple(reader.fieldnames or ())
    kept = [row for row in rows if row.get("step", "").isdigit() and int(row["step"]) <= step]
    last = int(kept[-1]["step"]) if kept else None
    columns_now = columns_now or METRICS_COLUMNS
    if len(kept) == len(rows) and columns == columns_now:
        return last
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns_now, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(kept)
    return last


def _follow(config: TrainConfig, run: Path, resume: bool, device) -> None:
    """A rank other than 0 of a data-parallel run: the same model, optimiser and learner, its
    share of the episodes, and nothing written."""
    from gridnav.env import load_environments


    checkpoint = load_checkpoint(run) if resume else None
    torch.manual_seed(config.seed)
    environments = load_environments(config.data, config.image_size, config.targets)
    model = build_model(config, len(environments))
    if checkpoint:
        restore_model(run / CHECKPOINT, model, checkpoint["model"])
    model.to(device)
    optimizer = build_optimizer(config, model)
    if checkpoint:
        restore_optimizer(optimizer, checkpoint["optimizer"], run / CHECKPOINT)
    engine = Synchronous(config, environments, model, optimizer, int(checkpoint["step"]) if checkpoint else 0,
                         int(checkpoint.get("updates", 0)) if checkpoint else 0, device)
    for _ in engine.reports():
        pass
    engine.close()


class _Workers:
    """A3C: the hogwild worker processes, and the stream of what they report."""

    def __init__(self, config, payload, model, optimizer, start_step, start_updates):
        context = mp.get_context("spawn")
        self.config = config
        self.counter = context.Value("q", start_step)
        self.done_updates = context.Value("q", start_updates)  # optimiser steps, all workers together
        self.lr_scale = context.Value("d", 1.0)  # the finishing phase's factor on the learning rate
        self._stop = context.Event()
        self.queue = context.Queue()
        self.processes = [context.Process(target=_worker, daemon=True,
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


def _train(config: TrainConfig, run: Path, resume: bool, progress, echo, device) -> dict:
    from tqdm import tqdm

    from gridnav.env import load_environments
    from gridnav.outputs import atomic_output, check_free_space


    checkpoint = load_checkpoint(run) if resume else None
    if not resume and (run / CHECKPOINT).exists():
        raise GridnavError(f"{run}: already holds a run; pass --resume {run} to continue it, or another --out")
    if checkpoint:
        _check_resume(run, config, checkpoint)
    torch.manual_seed(config.seed)
    environments = load_environments(config.data, config.image_size, config.targets)
    names = [e.name for e in environments]
    payload = [(e.name, [torch.from_numpy(np.ascontiguousarray(a)).share_memory_() for a in
                         (e.views, e.valid, e.next_state, e.shortest_path, e.targets)]) for e in environments]
    model = build_model(config, len(environments))
    start_step = start_updates = 0
    tracker = _Tracker(names, config.window, config.converged_at, checkpoint and checkpoint["history"],
                       by_episodes=config.converge_on == "training")
    if checkpoint:
        restore_model(run / CHECKPOINT, model, checkpoint["model"])
        start_step = int(checkpoint["step"])
        start_updates = int(checkpoint.get("updates", 0))  # checkpoints before updates were counted: 0
    before = checkpoint.get("seconds") if checkpoint else 0.0  # unknown (None) in checkpoints before it was kept

    def so_far():
        return None if before is None else round(before + time.perf_counter() - started, 1)
    if config.algo == "a3c":
        model.share_memory()
    else:
        model.to(device)
    optimizer = build_optimizer(config, model)
    if checkpoint:
        restore_optimizer(optimizer, checkpoint["optimizer"], run / CHECKPOINT)
    check_free_space(run / CHECKPOINT, checkpoint_bytes(model), "the checkpoint")  # before any work is done
    if start_step >= config.steps:
        raise GridnavError(f"{run}: the run already has {start_step} of its {config.steps} steps; pass a larger "
                           f"--steps to continue it")
    with atomic_output(run / "config.json") as tmp:
        tmp.write_text(json.dumps(config.to_dict(), indent=2))
    last_evaluation = start_step  # frozen evaluations fall on the multiples of eval_every, resumed or not
    if resume:
        _metrics_up_to(run / "metrics.csv", start_step)
        last_evaluation = _metrics_up_to(run / EVALUATIONS, start_step, EVALUATION_COLUMNS) or start_step

    if config.algo == "a3c":
        engine = _Workers(config, payload, model, optimizer, start_step, start_updates)
    else:
        engine = Synchronous(config, environments, model, optimizer, start_step, start_updates, device)
    metrics_path = run / "metrics.csv"
    new_metrics = not metrics_path.exists() or not resume
    metrics = open(metrics_path, "w" if new_metrics else "a", newline="")  # noqa: SIM115 -- closed after the loop
    writer = csv.DictWriter(metrics, fieldnames=METRICS_COLUMNS)
    if new_metrics:
        writer.writeheader()
    board = _tensorboard(run)
    bar = tqdm(total=config.steps, initial=start_step, unit="step", file=sys.stderr, dynamic_ncols=True,
               disable=None if progress is None else not progress)
    started, last_log, last_step, last_checkpoint = time.perf_counter(), start_step, start_step, start_step
    evaluation = None
    first_seen = None  # (time, step) of the first report: the rate after start-up is measured from there

    def finishing():
        """Once converged: lower the learning rate for the finishing phase (finish_steps), if any."""
        if config.finish_steps and tracker.converged:
            engine.scale_lr(config.finish_lr_factor)

    def finished(step) -> bool:
        """Converged, and the finishing phase (if any) done: where stop_at_convergence stops."""
        return bool(tracker.converged) and step >= tracker.converged["step"] + config.finish_steps

    finishing()  # a resumed run that had converged goes on finishing
    engine.start()
    try:
        for kind, env, data in engine.reports():
            if first_seen is None:
                first_seen = (time.perf_counter(), engine.step)
            if kind == "episode":
                tracker.episode(env, data)
                if tracker.converged and "updates" not in tracker.converged:  # as the main process sees it
                    tracker.converged["updates"] = int(engine.updates)
                    tracker.converged["seconds"] = so_far()
                    finishing()
                if config.stop_at_convergence and finished(engine.step):
                    engine.stop()
            elif kind == "losses":
                tracker.add_losses(env, data)
            done = engine.updates  # read first: a worker counts its steps before its update
            step = engine.step
            bar.update(step - bar.n)
            bar.set_postfix_str(" ".join(f"{n[:10]} {tracker.success(e):.0%}" for e, n in enumerate(names)),
                                refresh=False)
            if step - last_log >= config.log_every:
                rate = (step - last_step) / max(1e-9, time.perf_counter() - started)
                _log(writer, board, tracker.rows(step, rate, done), echo if bar.disable else None)
                metrics.flush()
                if step - last_checkpoint >= config.checkpoint_every:
                    _save_checkpoint(run, model, optimizer, config, step, tracker, done, so_far())
                    last_checkpoint = step
                last_log = step
            if config.eval_every and step // config.eval_every > last_evaluation // config.eval_every:
                evaluation = _frozen_evaluation(run, model, config, environments, step, done, so_far(), board,
                                                echo if bar.disable else None)
                last_evaluation = step
                if config.converge_on == "evaluation" and tracker.converged is None and \
                        all(e["success_pct"] >= 100 * config.converged_at for e in evaluation["environments"]):
                    tracker.converged = {"step": int(step), "episodes": int(sum(tracker.episodes)),
                                         "episodes_per_env": list(tracker.episodes), "updates": int(done),
                                         "seconds": so_far(), "on": "frozen evaluation"}
                    finishing()
                    if config.stop_at_convergence and finished(step):
                        engine.stop()
    finally:
        engine.close()
        bar.close()
    seconds = time.perf_counter() - started
    step, updates = engine.step, engine.updates
    rate = (step - start_step) / max(1e-9, seconds)
    if step != last_log:
        _log(writer, board, tracker.rows(step, rate, updates), None)
    metrics.close()
    training_seconds = so_far()
    _save_checkpoint(run, model, optimizer, config, step, tracker, updates, training_seconds)
    summary = {"model": config.model, "algo": config.algo, "device": str(device), "world_size": world()[1],
               "environments": names, "steps": int(step), "updates": int(updates),
               "episodes": tracker.episodes,
               "rolling_success": [round(tracker.success(e), 4) for e in range(len(names))],
               "rolling_length": [round(tracker.length(e), 2) for e in range(len(names))],
               "converged": tracker.converged, "seconds": round(seconds, 1), "training_seconds": training_seconds,
               "steps_per_s": round(rate, 1),
               "steps_per_s_after_startup": None if first_seen is None else
               round((step - first_seen[1]) / max(1e-9, time.perf_counter() - first_seen[0]), 1),
               "workers": config.workers, "resumed_from_step": start_step if resume else None,
               "finish": None if not (config.finish_steps and tracker.converged) else {
                   "from_step": tracker.converged["step"], "steps": config.finish_steps,
                   "lr_factor": config.finish_lr_factor, "done": finished(step)},
               "last_evaluation": evaluation and {"step": evaluation["step"], "success_pct": [
                   round(e["success_pct"], 2) for e in evaluation["environments"]]}}
    with atomic_output(run / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    if board:
        board.close()
    converged = (f"converged at step {tracker.converged['step']} ({tracker.converged['episodes']} episodes)"
                 if tracker.converged else "not converged")
    echo(f"{run}: {config.model}, {step} steps in {seconds:.0f} s ({rate:.0f} steps/s), {converged}; success "
         + ", ".join(f"{n} {tracker.success(e):.0%}" for e, n in enumerate(names)))
    return summary


EVALUATIONS = "evaluations.csv"
EVALUATION_COLUMNS = ("step", "updates", "seconds", "env", "env_name", "episodes", "success_pct", "spl",
                      "episode_length")


def _frozen_evaluation(run: Path, model, config, environments, step, updates, seconds, board, echo) -> dict:
    """Evaluate a snapshot of the shared weights on fresh episodes, without learning, and
    append it to ``RUN/evaluations.csv``. Unlike the training episodes' success (their
    weights are updated every few steps on the very episode they act in), this is what the
    policy does. Sampled actions, ``eval_episodes`` split over the environments, seeded by
    the step."""
    from .evaluate import evaluate_policy

    threads = torch.get_num_threads()
    with torch.random.fork_rng(devices=[]):  # neither the snapshot's initialisation nor the evaluation's
        snapshot = build_model(config, len(environments))  # seed may move a learner in this process (A2C)
        snapshot.load_state_dict(model.state_dict())
        snapshot.eval()
        report = evaluate_policy(snapshot, config.data, environments=environments, image_size=config.image_size,
                                 max_steps=config.max_steps, episodes=max(config.eval_episodes, len(environments)),
                                 seed=(config.seed * 1_000_003 + step) % 2**31)
    torch.set_num_threads(threads)
    report["step"] = int(step)
    path = run / EVALUATIONS
    new = not path.exists()
    with open(path, "a", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=EVALUATION_COLUMNS, extrasaction="ignore")
        if new:
            writer.writeheader()
        for e, result in enumerate(report["environments"]):
            writer.writerow(result | {"step": step, "updates": updates, "seconds": seconds, "env": e,
                                      "env_name": result["env"]})
    if board:
        for result in report["environments"]:
            board.add_scalar(f"{result['env']}/frozen_success", result["success_pct"], step)
    if echo:
        echo(f"step {step}: frozen evaluation, success " + ", ".join(
            f"{r['env']} {r['success_pct']:.0f}%" for r in report["environments"]))
    return report


def _log(writer, board, rows, echo):
    for row in rows:
        writer.writerow(row)
        if board:
            for key in ("rolling_success", "rolling_length", "rc_accuracy", "policy_loss", "value_loss", "entropy",
                        "rc_loss"):
                value = row[key]
                if not (isinstance(value, float) and math.isnan(value)):
                    board.add_scalar(f"{row['env_name']}/{key}", value, row["step"])
    if echo and rows:
        echo(f"step {rows[0]['step']}: {rows[0]['steps_per_s']:.0f} steps/s; "
             + ", ".join(f"{r['env_name']} {r['rolling_success']:.0%}" for r in rows))


def _tensorboard(run: Path):
    """A TensorBoard writer when tensorboard is installed, else None."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(run / "tensorboard"))


def resolve_resume(run, overrides: dict) -> TrainConfig:
    """The saved configuration of a run, with the given overrides applied."""
    checkpoint = load_checkpoint(run)
    values = dict(checkpoint["config"])
    values.update(overrides)
    return saved_config(values, f"{Path(run) / CHECKPOINT}")
