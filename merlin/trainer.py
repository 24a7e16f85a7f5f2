"""``gridnav train``: training MERLIN and the Zhu et al. 2017 baseline on grid files, the
main process.

:func:`train` takes the run folder (its lock, a resume's checks), starts or restores the
model and optimiser (:class:`_Start`, the same on every rank), and runs one of two engines,
which learn with the same core (:mod:`merlin.learner`): A3C's hogwild worker processes
(:mod:`merlin.a3c`, the paper's method, the default) or the synchronous learner
(:mod:`merlin.sync`, ``--algo a2c``, or PPO on it, ``--algo ppo``, on any device and over torchrun
ranks). Both report
finished episodes and loss sums; the main process gathers them into per-environment rolling
statistics (:class:`_Tracker`), writes metrics (:class:`_Metrics`: ``RUN/metrics.csv``,
TensorBoard) and checkpoints, shows progress, and detects convergence
(:class:`_Convergence`): the first step at which every environment's success rate over its
last ``window`` episodes is at least ``converged_at``. With ``eval_every`` it also evaluates
a snapshot of the weights on fresh episodes without learning (``RUN/evaluations.csv``), and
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
from tqdm import tqdm

from gridnav.env import load_environments, resolve_device
from gridnav.errors import GridnavError, one_line
from gridnav.outputs import atomic_output, check_free_space, check_writable, os_problem

from .a3c import Episodes, Rollout, Workers, collect, worker_environments  # noqa: F401  (public here too)
from .checkpoint import CHECKPOINT, checkpoint_bytes, load_checkpoint, restore_model
from .config import TrainConfig, saved_config
from .evaluate import evaluate_policy
from .learner import (  # noqa: F401  (the learner core's names are public here too)
    SharedAdam,
    SharedRMSprop,
    a3c_loss,
    build_optimizer,
    learning_rate,
    n_step_returns,
    restore_optimizer,
)
from .models import build_model
from .pretrain import PRETRAIN, pretrain
from .report import EVALUATION_COLUMNS, EVALUATIONS
from .sync import Proximal, Synchronous, start_distributed, world

#: Where a run of ``init_from`` records the run its first weights came from.
INIT_FROM = "init_from.json"
METRICS_COLUMNS = ("step", "updates", "env", "env_name", "episodes", "rolling_success", "rolling_length", "rc_accuracy",
                   "policy_loss", "value_loss", "entropy", "rc_loss", "action_loss", "lr", "steps_per_s")


class _Tracker:
    """Per-environment rolling episode statistics, losses, and convergence."""

    def __init__(self, names, window, threshold, history=None, by_episodes=True, from_step=0):
        self.by_episodes = by_episodes  # convergence from the training episodes (else from frozen evaluations)
        self.from_step = from_step      # the episodes that end before it do not count for convergence (a curriculum)
        self.names = names
        self.window = window
        self.threshold = threshold
        self.episodes = [0] * len(names)
        self.recent = [deque(maxlen=window) for _ in names]
        self.losses = [dict() for _ in names]
        self.converged = None
        self.counted = [0] * len(names)  # episodes that ended at from_step or after
        if history:
            self.episodes = list(history["episodes"])
            self.counted = list(history.get("counted", self.episodes))
            for recent, items in zip(self.recent, history["recent"]):
                recent.extend(tuple(item) for item in items)
            self.converged = history.get("converged")

    def episode(self, env, result):
        self.episodes[env] += 1
        self.recent[env].append((int(result["success"]), int(result["length"])))
        self.counted[env] += int(result["step"]) >= self.from_step
        if self.converged is None and self.by_episodes and all(n >= self.window for n in self.counted) and \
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
                "converged": self.converged, "counted": list(self.counted)}


def _save_checkpoint(run: Path, model, optimizer, config, step, tracker, updates=0, seconds=None):
    """The checkpoint, written atomically (the metrics rows after its step are dropped on resume).
    ``seconds``: the training time of the run so far, every resumed part together (None when a
    checkpoint it was resumed from did not record it)."""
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
    and ``"ppo"`` (:mod:`merlin.sync`) on any device."""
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
        if config.algo == "a3c":
            raise GridnavError(f"torchrun started {size} processes: data-parallel training is the synchronous "
                               f"learner's; pass --algo a2c (or ppo)")
        if config.steps == 0:
            raise GridnavError(f"--steps 0 (the imitation pretraining alone) runs in one process; torchrun started "
                               f"{size}: run it with gridnav train, then start the data-parallel run from it with "
                               f"--init-from")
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
            for name in (".lock", "config.json", "metrics.csv", PRETRAIN, INIT_FROM):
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
    changed = _shape_changes(config, saved)
    if changed:
        raise GridnavError(f"{run}: --resume cannot change {', '.join(changed)} (the saved weights have their "
                           f"shape); start a new run with --out instead")


def _shape_changes(config: TrainConfig, saved: TrainConfig) -> list[str]:
    """The options that shape the weights on which ``config`` differs from ``saved`` (the count
    of environments, which sizes the experts and the room classifier, is checked by each caller
    in its own words)."""
    shaped = ("model", "image_size", "feature_dim", "hidden", "experts", "zhu_heads", "zhu_width", "zhu_norm",
              "zhu_room_classifier", "merlin_norm", "zhu_aux_input")
    changed = [name for name in shaped if getattr(config, name) != getattr(saved, name)]
    if (config.aux_actions > 0) != (saved.aux_actions > 0):  # the action predictor's weights exist or not
        changed.append("aux_actions between 0 and more")
    return changed


def _initial_weights(config: TrainConfig) -> dict:
    """``init_from``: the source run's checkpoint (a run folder or its checkpoint.pt), refused
    in one line where its weights were shaped by other options."""
    source = Path(config.init_from)
    folder = source.parent if source.is_file() else source
    checkpoint = load_checkpoint(folder)
    saved = saved_config(checkpoint["config"], str(folder / CHECKPOINT))
    changed = _shape_changes(config, saved)
    if len(config.data) != len(saved.data):
        changed.append(f"the number of environments ({len(saved.data)} there, {len(config.data)} here)")
    if changed:
        raise GridnavError(f"{folder / CHECKPOINT}: --init-from needs weights of the same shape, but that run was "
                           f"trained with other {', '.join(changed)}; start from a run of these options, or set "
                           f"them as that run had them")
    return checkpoint


def _metrics_up_to(path: Path, step: int, columns_now=None):
    """Drop the metrics rows after ``step``: a run killed while saving its checkpoint wrote rows
    the checkpoint does not hold, and the resumed run writes them again (the step column stays
    monotonic). A file of an older gridnav gets today's columns (blank where it had none).
    Rewritten atomically. Returns the step of the last row kept (None: none)."""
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


class _Start:
    """What a run starts from, fresh or restored from its checkpoint: the environments in
    memory, the model and its optimiser (shared for A3C's workers, on ``device`` for A2C),
    the step, update count and training seconds so far (None: a checkpoint that did not keep
    them). Built the same way on every rank, so every rank draws the same initial weights."""

    def __init__(self, config: TrainConfig, run: Path, checkpoint: dict | None, device):
        torch.manual_seed(config.seed)
        self.environments = load_environments(config.data, config.image_size, config.targets)
        self.model = build_model(config, len(self.environments))
        self.step = self.updates = 0
        self.seconds = 0.0
        self.source = None  # init_from: where a new run's first weights came from
        if not checkpoint and config.init_from:
            source = _initial_weights(config)
            restore_model(config.init_from, self.model, source["model"])
            self.source = {"path": config.init_from, "step": int(source["step"]),
                           "training_seconds": source.get("seconds")}
        if checkpoint:
            restore_model(run / CHECKPOINT, self.model, checkpoint["model"])
            self.step = int(checkpoint["step"])
            self.updates = int(checkpoint.get("updates", 0))  # checkpoints before updates were counted: 0
            self.seconds = checkpoint.get("seconds")  # unknown (None) in checkpoints before it was kept
        if config.algo == "a3c" or torch.device(device).type == "cpu":
            # the convolutions' weights in NHWC, as the views' tensors already are (models.images):
            # oneDNN's kernels then need no conversion (tools/bench_kernels.py: 7% of a worker's rollout)
            self.model.to(memory_format=torch.channels_last)
        if config.algo == "a3c":
            self.model.share_memory()
        else:
            self.model.to(device)
        self.optimizer = build_optimizer(config, self.model)
        if checkpoint:
            restore_optimizer(self.optimizer, checkpoint["optimizer"], run / CHECKPOINT)

    def pretrain(self, config: TrainConfig, run: Path, device, echo) -> None:
        """Imitation pretraining of a new run's weights in place (``pretrain_samples``; rank 0:
        the other ranks start from its weights), recorded in ``RUN/pretrain.json``; its seconds
        count in the run's training time."""
        echo(f"imitation pretraining: {config.pretrain_samples:,} (start view, target view) pairs before the first "
             f"env step (--pretrain-samples; 0: none, as the paper)")
        report = pretrain(self.model, self.environments, config.pretrain_samples, config.pretrain_lr, config.seed,
                          next(self.model.parameters()).device, echo, rooms=config.pretrain_rooms,
                          schedule=config.pretrain_schedule, share=config.pretrain_share,
                          localise=config.pretrain_localise)
        self.seconds += report["seconds"]
        with atomic_output(run / PRETRAIN) as tmp:
            tmp.write_text(json.dumps(report, indent=2))

    def engine(self, config: TrainConfig, device):
        """The engine that learns: A3C's worker processes or the synchronous learner."""
        if config.algo == "a3c":
            payload = [(e.name, [torch.from_numpy(np.ascontiguousarray(a)).share_memory_() for a in
                                 (e.views, e.valid, e.next_state, e.shortest_path, e.targets)])
                       for e in self.environments]
            return Workers(config, payload, self.model, self.optimizer, self.step, self.updates)
        engine = Proximal if config.algo == "ppo" else Synchronous
        return engine(config, self.environments, self.model, self.optimizer, self.step, self.updates, device)


def _follow(config: TrainConfig, run: Path, resume: bool, device) -> None:
    """A rank other than 0 of a data-parallel run: the same model, optimiser and learner, its
    share of the episodes, and nothing written."""
    start = _Start(config, run, load_checkpoint(run) if resume else None, device)
    engine = start.engine(config, device)
    for _ in engine.reports():
        pass
    engine.close()


class _Metrics:
    """``RUN/metrics.csv`` (appended to on resume), TensorBoard where installed, and a line
    on ``echo`` per log when there is no progress bar."""

    def __init__(self, run: Path, resume: bool, echo):
        path = run / "metrics.csv"
        new = not path.exists() or not resume
        self.stream = open(path, "w" if new else "a", newline="")  # noqa: SIM115 -- closed by close()
        self.writer = csv.DictWriter(self.stream, fieldnames=METRICS_COLUMNS)
        if new:
            self.writer.writeheader()
        self.board = _tensorboard(run)
        self.echo = echo

    def write(self, rows, echo=True):
        _log(self.writer, self.board, rows, self.echo if echo else None)
        self.stream.flush()

    def close(self):
        self.stream.close()
        if self.board:
            self.board.close()


class _Convergence:
    """When the run has converged (from the training episodes, or with ``converge_on =
    "evaluation"`` from the frozen evaluations), its finishing phase at a lower learning rate
    (``finish_steps``), and when ``stop_at_convergence`` stops it."""

    def __init__(self, config: TrainConfig, tracker: "_Tracker", engine):
        self.config, self.tracker, self.engine = config, tracker, engine
        self.finishing()  # a resumed run that had converged goes on finishing

    def finishing(self):
        """Once converged: lower the learning rate for the finishing phase, if any."""
        if self.config.finish_steps and self.tracker.converged:
            self.engine.scale_lr(self.config.finish_lr_factor)

    def finished(self, step) -> bool:
        """Converged, and the finishing phase (if any) done."""
        converged = self.tracker.converged
        return bool(converged) and step >= converged["step"] + self.config.finish_steps

    def after_episode(self, seconds):
        """The training episodes may have converged: record it as the main process sees it."""
        converged = self.tracker.converged
        if converged and "updates" not in converged:
            converged["updates"] = int(self.engine.updates)
            converged["seconds"] = seconds
            self.finishing()
        if self.config.stop_at_convergence and self.finished(self.engine.step):
            self.engine.stop()

    def after_evaluation(self, evaluation: dict, step: int, updates: int, seconds):
        """A frozen evaluation may be where the run converges (``converge_on = "evaluation"``)."""
        tracker = self.tracker
        if self.config.converge_on != "evaluation" or tracker.converged is not None or \
                not all(e["success_pct"] >= 100 * self.config.converged_at for e in evaluation["environments"]):
            return
        tracker.converged = {"step": int(step), "episodes": int(sum(tracker.episodes)),
                             "episodes_per_env": list(tracker.episodes), "updates": int(updates),
                             "seconds": seconds, "on": "frozen evaluation"}
        self.finishing()
        if self.config.stop_at_convergence and self.finished(step):
            self.engine.stop()


def _train(config: TrainConfig, run: Path, resume: bool, progress, echo, device) -> dict:
    """Rank 0's training (see :func:`train`): restore or start, then read the engine's
    reports (episodes, loss sums) into the tracker, the metrics, the checkpoints, the frozen
    evaluations and the convergence, then write the summary."""
    start, tracker, last_evaluation = _begin(config, run, resume, device, echo)
    environments, model, optimizer, start_step = start.environments, start.model, start.optimizer, start.step
    names = [e.name for e in environments]
    if config.steps == 0:  # the imitation pretraining alone: its weights are the run's (checkpoint at step 0)
        return _pretrained_only(config, run, start, tracker, device, echo)
    engine = start.engine(config, device)
    metrics = _Metrics(run, resume, echo)
    bar = tqdm(total=config.steps, initial=start_step, unit="step", file=sys.stderr, dynamic_ncols=True,
               disable=None if progress is None else not progress)
    metrics.echo = echo if bar.disable else None
    started, last_log, last_checkpoint = time.perf_counter(), start_step, start_step
    evaluation = None
    first_seen = None  # (time, step) of the first report: the rate after start-up is measured from there

    def so_far():
        return None if start.seconds is None else round(start.seconds + time.perf_counter() - started, 1)

    convergence = _Convergence(config, tracker, engine)
    engine.start()
    try:
        for kind, env, data in engine.reports():
            if first_seen is None:
                first_seen = (time.perf_counter(), engine.step)
            if kind == "episode":
                tracker.episode(env, data)
                convergence.after_episode(so_far())
            elif kind == "losses":
                tracker.add_losses(env, data)
            done = engine.updates  # read first: a worker counts its steps before its update
            step = engine.step
            bar.update(step - bar.n)
            bar.set_postfix_str(" ".join(f"{n[:10]} {tracker.success(e):.0%}" for e, n in enumerate(names)),
                                refresh=False)
            if step - last_log >= config.log_every:
                rate = (step - start_step) / max(1e-9, time.perf_counter() - started)
                metrics.write(tracker.rows(step, rate, done))
                if step - last_checkpoint >= config.checkpoint_every:
                    _save_checkpoint(run, model, optimizer, config, step, tracker, done, so_far())
                    last_checkpoint = step
                last_log = step
            if config.eval_every and step // config.eval_every > last_evaluation // config.eval_every:
                evaluation = _frozen_evaluation(run, model, config, environments, step, done, so_far(),
                                                metrics.board, metrics.echo)
                last_evaluation = step
                convergence.after_evaluation(evaluation, step, done, so_far())
    finally:
        engine.close()
        bar.close()
    seconds = time.perf_counter() - started
    step, updates = engine.step, engine.updates
    rate = (step - start_step) / max(1e-9, seconds)
    if step != last_log:
        metrics.write(tracker.rows(step, rate, updates), echo=False)
    training_seconds = so_far()
    _save_checkpoint(run, model, optimizer, config, step, tracker, updates, training_seconds)
    summary = _summary(config, device, names, tracker, convergence, step, updates, seconds, training_seconds,
                       rate, first_seen, start_step if resume else None, evaluation,
                       json.loads((run / PRETRAIN).read_text()) if (run / PRETRAIN).exists() else None,
                       json.loads((run / INIT_FROM).read_text()) if (run / INIT_FROM).exists() else None)
    with atomic_output(run / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    metrics.close()
    converged = (f"converged at step {tracker.converged['step']} ({tracker.converged['episodes']} episodes)"
                 if tracker.converged else "not converged")
    echo(f"{run}: {config.model}, {step} steps in {seconds:.0f} s ({rate:.0f} steps/s), {converged}; success "
         + ", ".join(f"{n} {tracker.success(e):.0%}" for e, n in enumerate(names)))
    return summary


def _pretrained_only(config: TrainConfig, run: Path, start: "_Start", tracker, device, echo) -> dict:
    """The summary of a run of ``steps = 0``: its imitation pretraining, no env step."""
    summary = _summary(config, device, [e.name for e in start.environments], tracker, _Convergence(config, tracker,
                       None), 0, 0, start.seconds, start.seconds, 0.0, None, None, None,
                       json.loads((run / PRETRAIN).read_text()), start.source)
    with atomic_output(run / "summary.json") as tmp:
        tmp.write_text(json.dumps(summary, indent=2))
    echo(f"{run}: {config.model}, imitation pretraining alone ({summary['pretrain']['samples']:,} pairs in "
         f"{start.seconds:.0f} s), no env step")
    return summary


def _begin(config: TrainConfig, run: Path, resume: bool, device, echo=print):
    """(start, tracker, last evaluation step) of rank 0: the run restored (its checks first)
    or started, its config written, and a resumed run's metrics cut back to its checkpoint."""
    checkpoint = load_checkpoint(run) if resume else None
    if not resume and (run / CHECKPOINT).exists():
        raise GridnavError(f"{run}: already holds a run; pass --resume {run} to continue it, or another --out")
    if checkpoint:
        _check_resume(run, config, checkpoint)
    start = _Start(config, run, checkpoint, device)
    tracker = _Tracker([e.name for e in start.environments], config.window, config.converged_at,
                       checkpoint and checkpoint["history"], by_episodes=config.converge_on == "training",
                       from_step=config.curriculum_steps)
    check_free_space(run / CHECKPOINT, checkpoint_bytes(start.model), "the checkpoint")  # before any work is done
    if start.step >= config.steps and (checkpoint or config.steps):  # steps 0: a new run's pretraining alone
        raise GridnavError(f"{run}: the run already has {start.step} of its {config.steps} steps; pass a larger "
                           f"--steps to continue it")
    with atomic_output(run / "config.json") as tmp:
        tmp.write_text(json.dumps(config.to_dict(), indent=2))
    if start.source:
        with atomic_output(run / INIT_FROM) as tmp:
            tmp.write_text(json.dumps(start.source, indent=2))
    if not checkpoint and config.pretrain_samples:
        start.pretrain(config, run, device, echo)
        _save_checkpoint(run, start.model, start.optimizer, config, 0, tracker, 0, start.seconds)  # not again
    last_evaluation = start.step  # frozen evaluations fall on the multiples of eval_every, resumed or not
    if resume:
        _metrics_up_to(run / "metrics.csv", start.step)
        last_evaluation = _metrics_up_to(run / EVALUATIONS, start.step, EVALUATION_COLUMNS) or start.step
    return start, tracker, last_evaluation


def _summary(config, device, names, tracker, convergence, step, updates, seconds, training_seconds, rate,
             first_seen, resumed_from, evaluation, pretrained=None, source=None) -> dict:
    """``RUN/summary.json``: what the run did, as ``train`` returns it (``pretrain``: the
    imitation pretraining's samples, updates and seconds, or None; ``init_from``: the run its
    first weights came from, that run's step and training seconds, which this run's
    ``training_seconds`` do not include, or None)."""
    return {"model": config.model, "algo": config.algo, "device": str(device), "world_size": world()[1],
            "environments": names, "steps": int(step), "updates": int(updates),
            "episodes": tracker.episodes,
            "rolling_success": [round(tracker.success(e), 4) for e in range(len(names))],
            "rolling_length": [round(tracker.length(e), 2) for e in range(len(names))],
            "converged": tracker.converged, "seconds": round(seconds, 1), "training_seconds": training_seconds,
            "steps_per_s": round(rate, 1),
            "steps_per_s_after_startup": None if first_seen is None else
            round((step - first_seen[1]) / max(1e-9, time.perf_counter() - first_seen[0]), 1),
            "workers": config.workers, "resumed_from_step": resumed_from, "pretrain": pretrained,
            "init_from": source,
            "finish": None if not (config.finish_steps and tracker.converged) else {
                "from_step": tracker.converged["step"], "steps": config.finish_steps,
                "lr_factor": config.finish_lr_factor, "done": convergence.finished(step)},
            "last_evaluation": evaluation and {"step": evaluation["step"], "success_pct": [
                round(e["success_pct"], 2) for e in evaluation["environments"]]}}


def _frozen_evaluation(run: Path, model, config, environments, step, updates, seconds, board, echo) -> dict:
    """Evaluate a snapshot of the shared weights on fresh episodes, without learning, and
    append it to ``RUN/evaluations.csv``. Unlike the training episodes' success (their
    weights are updated every few steps on the very episode they act in), this is what the
    policy does. Sampled actions, ``eval_episodes`` split over the environments, seeded by
    the step."""
    with torch.random.fork_rng(devices=[]):  # neither the snapshot's initialisation nor the evaluation's
        snapshot = build_model(config, len(environments))  # seed may move a learner in this process (A2C)
        snapshot.load_state_dict(model.state_dict())
        snapshot.eval()
        report = evaluate_policy(snapshot, config.data, environments=environments, image_size=config.image_size,
                                 max_steps=config.max_steps, episodes=max(config.eval_episodes, len(environments)),
                                 seed=(config.seed * 1_000_003 + step) % 2**31)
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
    if overrides.get("init_from", values.get("init_from")) != values.get("init_from"):
        raise GridnavError(f"{run}: --init-from sets a new run's first weights; a resumed run goes on from its own "
                           f"checkpoint: leave --init-from out, or start a new run with --out")
    values.update(overrides)
    return saved_config(values, f"{Path(run) / CHECKPOINT}")
