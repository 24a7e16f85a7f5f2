"""The experiments' run cache: a run folder is trained, resumed or reused, and an evaluation
computed or reused, by the options that make it what it is.

:func:`train_or_reuse` (formerly ``trained``) gives a run's summary, training it only when no
finished run of the same options is there (resuming a stopped one); :func:`evaluate_or_reuse`
(formerly ``evaluated``) gives an evaluation kept in ``RUN/evaluations/`` while its checkpoint,
files and options are the same. :func:`run_state` says which a folder is; :func:`seed_groups`
checks that the runs under one label are seeds of one configuration.
"""

import hashlib
import json
import shutil
from pathlib import Path

from gridnav.errors import GridnavError
from gridnav.outputs import atomic_output

from .checkpoint import CHECKPOINT, load_checkpoint
from .config import TrainConfig, saved_config
from .evaluate import REPORT_FORMAT, evaluate
from .trainer import train

#: Options that do not make a run another run: a finished or stopped run is reused whatever they are.
#: The budget and the stop at convergence end a run without changing what it learnt up to its end:
#: a run that stopped at convergence is resumed to the budget when it should not have stopped.
IDENTITY_FREE = ("steps", "stop_at_convergence", "log_every", "checkpoint_every")


def train_or_reuse(run: Path, config: TrainConfig, label: str, echo=print, device="cpu") -> dict:
    """The summary of ``run`` trained with ``config``: a finished run with the same options is
    reused; a run with the same options stopped before its end (a kill, the end of a session)
    is resumed from its checkpoint; a run of the same options without a usable checkpoint (killed
    before its first) is trained afresh. A folder holding a run of other options, or files that
    are not a run, is never replaced: that would throw away its training."""
    state = run_state(run, config)
    if state == "finished":
        return json.loads((run / "summary.json").read_text())
    if state == "stopped":
        echo(f"resuming {label}, seed {config.seed} from its checkpoint: {config.steps} steps")
        return train(config, run, resume=True, progress=False, echo=echo, device=device)
    if run.exists():
        problem = _other_run(run, config)
        if problem:
            raise GridnavError(f"{run}: {problem}; replacing it would throw its training away: give this report "
                               f"another --runs folder, or remove {run} to train it again with these options")
        shutil.rmtree(run)
    echo(f"training {label}, seed {config.seed}: {config.steps} steps on {len(config.data)} environment(s)")
    return train(config, run, progress=False, echo=echo, device=device)


def evaluate_or_reuse(run: Path, files, **options) -> dict:
    """:func:`merlin.evaluate.evaluate` of ``run`` on ``files``, kept in ``RUN/evaluations/``
    and reused while the checkpoint, the files and the options are the same (an evaluation
    depends on them alone: its seed fixes every draw) and the report's format is current."""
    def identity(source: str):
        if source.lower().startswith(("http://", "https://")):
            return source
        stat = Path(source).stat()
        return [str(Path(source).resolve()), stat.st_size, stat.st_mtime_ns]

    if not (run / CHECKPOINT).is_file():
        raise GridnavError(f"{run / CHECKPOINT}: missing, so {run} cannot be evaluated (a committed run keeps its "
                           "logs and evaluations, not its weights: checkpoints are not in git); move the folder "
                           "aside and run the same command again to train it anew")
    with open(run / CHECKPOINT, "rb") as handle:
        weights = hashlib.file_digest(handle, "sha256").hexdigest()
    key = json.dumps({"checkpoint": weights, "files": [identity(str(f)) for f in files], "format": REPORT_FORMAT,
                      **{k: str(v) if k == "device" else v for k, v in sorted(options.items())}}, sort_keys=True)
    path = run / "evaluations" / f"{hashlib.sha256(key.encode()).hexdigest()[:16]}.json"
    try:
        return json.loads(path.read_text())["report"]
    except (OSError, ValueError, KeyError):
        pass
    report = evaluate(run, files, **options)
    path.parent.mkdir(exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps({"key": json.loads(key), "report": report}, indent=1))
    drop_superseded(path)
    return report


def drop_superseded(path: Path):
    """Remove the kept evaluations that ``path`` (a kept evaluation) makes again in a newer
    report format: the same key but for ``format``, so they would never be read again."""
    mine = json.loads(path.read_text())["key"]
    same = {k: v for k, v in mine.items() if k != "format"}
    for other in path.parent.glob("*.json"):
        if other == path:
            continue
        try:
            key = json.loads(other.read_text())["key"]
        except (OSError, ValueError, KeyError):
            continue
        if key.get("format") != mine.get("format") and {k: v for k, v in key.items() if k != "format"} == same:
            other.unlink()


def _other_run(run: Path, config: TrainConfig) -> str | None:
    """Why the folder ``run`` is not this configuration's run to replace, or None (empty, or a
    run of the same options whose checkpoint is missing or unusable)."""
    if not any(run.iterdir()):
        return None
    saved = _saved_config(run)
    if saved is None:
        return "holds files that are not a gridnav run (no readable config.json)"
    differ = _differing(saved, config)
    return f"holds a run with other options ({', '.join(differ)})" if differ else None


def _saved_config(run: Path) -> TrainConfig | None:
    """The configuration in ``RUN/config.json``; None when there is none readable."""
    try:
        return saved_config(json.loads((run / "config.json").read_text()), str(run / "config.json"))
    except (OSError, ValueError, GridnavError):
        return None


def _differing(saved: TrainConfig, config: TrainConfig) -> list[str]:
    """The options, other than :data:`IDENTITY_FREE`, in which two configurations differ (an
    option added since a run was made takes the value it had before it existed, so an old run
    does not differ in it); the budget, the stop at convergence and how often metrics and
    checkpoints are written do not change what a run learns."""
    return [k for k, v in saved.to_dict().items() if k not in IDENTITY_FREE and v != getattr(config, k)]


def run_state(run: Path, config: TrainConfig) -> str:
    """"finished" (the budget done, or converged when the run stops there), "stopped" (a
    checkpoint of the same options short of that) or "other"."""
    saved = _saved_config(run)
    if saved is None or _differing(saved, config):
        return "other"
    try:
        summary = json.loads((run / "summary.json").read_text())
    except (OSError, ValueError):
        summary = None
    done_at_convergence = config.stop_at_convergence and summary and summary.get("converged") and \
        (not config.finish_steps or (summary.get("finish") or {}).get("done"))  # and its finishing phase
    if summary and (summary["steps"] >= config.steps or done_at_convergence):
        return "finished"
    try:
        checkpoint = load_checkpoint(run) if (run / CHECKPOINT).exists() else None
    except GridnavError:
        return "other"
    if checkpoint is None:
        return "other"
    if checkpoint["step"] >= config.steps:  # killed after its last checkpoint, before its summary
        return "other"
    return "stopped"


#: Options in which the runs averaged under one label of the noise figure may differ: the seed,
#: how often they were evaluated, and :data:`IDENTITY_FREE` (their budget is compared on the steps
#: they trained, from ``summary.json``).
SEED_FREE = (*IDENTITY_FREE, "seed", "eval_every", "eval_episodes")


def seed_groups(runs: dict) -> dict:
    """``runs`` (label -> a run folder or a list of them) as label -> list of folders, checked:
    a folder given twice, a folder that is not a run (or has no checkpoint), or runs under one
    label that differ in options other than :data:`SEED_FREE` or in the env steps they trained
    (by more than one round of rollouts) raise :class:`~gridnav.errors.GridnavError`."""
    groups, seen = {}, {}
    for label, folders in runs.items():
        folders = [Path(folders)] if isinstance(folders, (str, Path)) else [Path(f) for f in folders]
        configs = []
        for folder in folders:
            if folder.resolve() in seen:
                raise GridnavError(f"{folder}: given twice (under {seen[folder.resolve()]!r} and {label!r}); "
                                   "give each run once")
            seen[folder.resolve()] = label
            configs.append(_saved_config(folder))
            if configs[-1] is None:
                raise GridnavError(f"{folder}: not a gridnav run (no readable config.json); pass a run folder")
            if not (folder / CHECKPOINT).is_file():
                raise GridnavError(f"{folder}: no {CHECKPOINT} (the weights to evaluate); pass the run's own "
                                   "folder, not a copy of its logs")
        for folder, config in zip(folders[1:], configs[1:]):
            differ = [k for k, v in configs[0].to_dict().items() if k not in SEED_FREE and v != getattr(config, k)]
            if differ:
                raise GridnavError(f"{folders[0]} and {folder}, both under {label!r}, were trained with different "
                                   f"options ({', '.join(differ)}); a label averages the seeds of one "
                                   "configuration: give the other run its own label")
        steps = {folder: _trained_steps(folder) for folder in folders}
        known = [n for n in steps.values() if n is not None]
        # the workers stop at their first update past the budget: equal budgets differ by < one round of rollouts
        round_ = configs[0].workers * configs[0].envs_per_worker * configs[0].t_max
        if known and (len(known) < len(steps) or max(known) - min(known) > round_):
            raise GridnavError(f"the runs under {label!r} trained for different numbers of env steps ("
                               + ", ".join(f"{folder}: {n}" for folder, n in steps.items()) + "); a label "
                               "averages the seeds of one budget: give the others their own labels")
        groups[label] = folders
    return groups


def _trained_steps(run: Path) -> int | None:
    """The env steps ``RUN/summary.json`` says the run trained; None without a readable one."""
    try:
        return int(json.loads((run / "summary.json").read_text())["steps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


#: the former names of :func:`train_or_reuse` and :func:`evaluate_or_reuse`
trained, evaluated = train_or_reuse, evaluate_or_reuse
