"""``gridnav experiment table``: the paper's Tables 1 and 2 on any set of grid files.

Models, each trained with the same budget (``steps`` env steps) and the same seeds:
Expert_i (zhu2017 on environment i alone), the Joint Expert (zhu2017 on all environments)
and MERLIN (on all). Each is evaluated on every environment, and so is a uniform random
policy ("Random walk", the reference a learnt policy must beat). The table gives, per model,
the average episode length on each environment and overall, the average reach-goal %
over the environments, SPL, collisions per episode, the room classifier's accuracy (MERLIN)
and the convergence step and updates; with several seeds, mean ± 95% confidence interval
over the seeds (Student's t). Written as ``table.md``, ``table.csv`` and ``table.json``
(which also holds every run's summary and full per-environment evaluation), with the
learning curves (rolling success, averaged over the environments a model trains on, against
env steps) in ``curves.png``. Finished runs are kept under ``runs/`` and reused when the
table is made again with the same options; stopped ones are resumed.

With fixed ``targets`` (per environment), every model is evaluated on those targets, and an
Expert_i trains on its own environment's targets, as in Zhu et al.'s per-scene targets.
"""

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from .config import TrainConfig

RANDOM = "Random walk"
#: Options that do not make a run another run: a finished or stopped run is reused whatever they are.
#: The budget and the stop at convergence end a run without changing what it learnt up to its end:
#: a run that stopped at convergence is resumed to the budget when it should not have stopped.
IDENTITY_FREE = ("steps", "stop_at_convergence", "log_every", "checkpoint_every")


def models_for(n_files: int) -> list[tuple[str, str, list[int]]]:
    """(label, model, indices of its training files) of every model in the table."""
    rows = [(f"Expert_{i + 1}", "zhu2017", [i]) for i in range(n_files)]
    rows.append(("Joint Expert", "zhu2017", list(range(n_files))))
    rows.append(("MERLIN", "merlin", list(range(n_files))))
    return rows


def run_table(files, out, base: TrainConfig, *, seeds: int = 1, episodes: int = 1000, runs=None, device="cpu",
              echo=print) -> dict:
    """Train, evaluate and tabulate every model (see the module docstring); the run folders
    go under ``runs`` (default OUT/runs), which another report may share."""
    from gridnav.outputs import output_folder

    from .evaluate import random_walk

    out = Path(out)
    runs = Path(runs) if runs is not None else out / "runs"
    check_inputs(files, out, runs)
    with output_folder(out), output_folder(runs):  # made now; removed again if a refusal leaves them empty
        files = [str(f) for f in files]
        results = []
        for label, model, own in models_for(len(files)):
            data = [files[i] for i in own]
            targets = None if base.targets is None else [base.targets[i] for i in own]  # an Expert_i: its own
            for seed in range(base.seed, base.seed + seeds):
                run = runs / f"{label.replace(' ', '_').lower()}_seed{seed}"
                config = replace(base, model=model, data=data, seed=seed, zhu_heads="shared", targets=targets)
                summary = trained(run, config, label, echo, device)
                report = evaluated(run, files, episodes=episodes, seed=seed, targets=base.targets, device=device)
                results.append({"label": label, "seed": seed, "run": str(run), "summary": summary,
                                "evaluation": report})
        for seed in range(base.seed, base.seed + seeds):  # the reference: the same starts and targets, uniform actions
            report = random_walk(files, episodes=episodes, seed=seed, max_steps=base.max_steps, targets=base.targets)
            results.append({"label": RANDOM, "seed": seed, "run": None, "summary": None, "evaluation": report})
        table = _tabulate(files, results)
        _write(out, table, results)
        write_curves(out / "curves.png", results)
        echo((out / "table.md").read_text())
        return table


def check_inputs(files, out, runs=None):
    """Before anything is trained, rendered or made: every grid file opens as a grid file (a
    file that is not HDF5, truncated, of another schema, or a URL nobody serves is refused by
    name), and the report and run folders can be made where they are asked for."""
    from gridnav.data.dataset import GridFile
    from gridnav.outputs import check_output_folder

    for path in files:
        with GridFile(path):
            pass
    for folder in (out, runs):
        if folder is not None:
            check_output_folder(folder)


def trained(run: Path, config: TrainConfig, label: str, echo=print, device="cpu") -> dict:
    """The summary of ``run`` trained with ``config``: a finished run with the same options is
    reused; a run with the same options stopped before its end (a kill, the end of a session)
    is resumed from its checkpoint; a run of the same options without a usable checkpoint (killed
    before its first) is trained afresh. A folder holding a run of other options, or files that
    are not a run, is never replaced: that would throw away its training."""
    import shutil

    from gridnav.errors import GridnavError

    from .trainer import train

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


def evaluated(run: Path, files, **options) -> dict:
    """:func:`merlin.evaluate.evaluate` of ``run`` on ``files``, kept in ``RUN/evaluations/``
    and reused while the checkpoint, the files and the options are the same (an evaluation
    depends on them alone: its seed fixes every draw) and the report's format is current."""
    import hashlib

    from gridnav.outputs import atomic_output

    from .checkpoint import CHECKPOINT
    from .evaluate import REPORT_FORMAT, evaluate

    def identity(source: str):
        if source.lower().startswith(("http://", "https://")):
            return source
        stat = Path(source).stat()
        return [str(Path(source).resolve()), stat.st_size, stat.st_mtime_ns]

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
    from gridnav.errors import GridnavError

    from .config import saved_config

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
    from gridnav.errors import GridnavError

    from .checkpoint import CHECKPOINT, load_checkpoint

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


def _tabulate(files, results) -> dict:
    from .report import mean_ci as stat

    names = [r["evaluation"]["environments"][i]["env"] for r in results[:1] for i in range(len(files))]
    rows = []
    for label in dict.fromkeys(r["label"] for r in results):
        mine = [r for r in results if r["label"] == label]

        envs = [stat([r["evaluation"]["environments"][i]["episode_length"] for r in mine]) for i in range(len(files))]
        reached = [stat([r["evaluation"]["environments"][i]["success_pct"] for r in mine]) for i in range(len(files))]
        converged = [r["summary"]["converged"] if r["summary"] and r["summary"]["converged"] else None
                     for r in mine]
        rows.append({
            "model": label,
            "episode_length": dict(zip(names, envs)),
            "env_success_pct": dict(zip(names, reached)),
            "overall_episode_length": stat([r["evaluation"]["overall"]["episode_length"] for r in mine]),
            "success_pct": stat([r["evaluation"]["overall"]["success_pct"] for r in mine]),
            "spl": stat([r["evaluation"]["overall"]["spl"] for r in mine]),
            "collisions": stat([r["evaluation"]["overall"]["collisions"] for r in mine]),
            "rc_accuracy_pct": stat([r["evaluation"]["overall"]["rc_accuracy_pct"] for r in mine]),
            "converge_step": stat([c and c["step"] for c in converged]),
            "converge_updates": stat([c and c.get("updates") for c in converged]),
            "converged_runs": sum(c is not None for c in converged),
            "seeds": len(mine),
        })
    return {"environments": names, "files": list(files), "rows": rows}


def _text(value, digits=2) -> str:
    """mean ± the half-width of its 95% confidence interval (the mean alone for one seed)."""
    if value is None:
        return "–"
    if value["ci95"] is not None:
        return f"{value['mean']:.{digits}f} ± {value['ci95']:.{digits}f}"
    return f"{value['mean']:.{digits}f}"


def _write(out: Path, table: dict, results):
    names = table["environments"]
    header = ["model"] + [f"{n} ep. length" for n in names] + [f"{n} reach goal %" for n in names] + [
        "avg. ep. length", "reach goal %", "SPL",
                                                               "collisions / episode", "RC accuracy %",
                                                               "converge step", "converge updates"]
    csv_rows = []
    for row in table["rows"]:
        converge = row["converge_step"]
        converge_text = _text(converge, 0) + ("" if row["converged_runs"] == row["seeds"] else
                                              f" ({row['converged_runs']}/{row['seeds']} runs)")
        if converge is None:
            converge_text = "–" if row["model"] == RANDOM else "not converged"
        cells = ([row["model"]] + [_text(row["episode_length"][n]) for n in names]
                 + [_text(row["env_success_pct"][n], 1) for n in names]
                 + [_text(row["overall_episode_length"]), _text(row["success_pct"], 1), _text(row["spl"], 3),
                    _text(row["collisions"]), _text(row["rc_accuracy_pct"], 1), converge_text,
                    _text(row["converge_updates"], 0)])
        csv_rows.append(dict(zip(header, cells)))
    steps = results[0]["summary"]["steps"] if results else 0
    seeds = table["rows"][0]["seeds"] if table["rows"] else 0
    note = (f"Each model trained for {steps} env steps per run, {seeds} seed(s), mean ± 95% confidence interval "
            f"over the seeds (Student's t); evaluated on every environment "
            f"({results[0]['evaluation']['overall']['episodes'] if results else 0} episodes per model and seed, "
            f"sampled actions). Converge step: the first step at which every training environment's rolling "
            f"success over 100 episodes reached 99%. {RANDOM}: uniform random actions on the same starts and "
            f"targets, untrained, for reference.")
    runs = [{"label": r["label"], "seed": r["seed"], "run": r["run"], "summary": r["summary"],
             "evaluation": r["evaluation"]} for r in results]  # per environment: success, SPL, collisions
    write_tables(out / "table", note, header, csv_rows, table | {"runs": runs})


def write_tables(stem: Path, note: str, header: list, rows: list, payload: dict, more: str = ""):
    """STEM.md (the note, a Markdown table and ``more``), STEM.csv and STEM.json, published together."""
    from gridnav.outputs import atomic_outputs

    from .evaluate import markdown

    paths = [stem.with_suffix(suffix) for suffix in (".md", ".csv", ".json")]
    with atomic_outputs(paths) as (md, csv_tmp, json_tmp):
        md.write_text(note + "\n\n" + markdown(header, rows) + (more and "\n" + more))
        with open(csv_tmp, "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=header)
            writer.writeheader()
            writer.writerows(rows)
        json_tmp.write_text(json.dumps(payload, indent=2))


def write_curves(path: Path, results):
    """Rolling success (mean over a model's training environments) against env steps; beside it,
    where runs made frozen evaluations during training (``--eval-every``), the frozen weights'
    success (mean over the evaluated environments): on random targets the two differ."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from gridnav.outputs import atomic_output

    labels = list(dict.fromkeys(r["label"] for r in results if r["run"]))
    colours = _colours(labels)
    frozen = {id(r): frozen_curve(Path(r["run"])) for r in results if r["run"]}
    panels = [("rolling success (last 100 training episodes)", None, lambda r: _curve(Path(r["run"]) / "metrics.csv"))]
    if any(curve[0] for curve in frozen.values()):
        panels.append(("frozen weights' success (RUN/evaluations.csv)", ".", lambda r: frozen[id(r)]))
    figure, all_axes = plt.subplots(1, len(panels), figsize=(7 * len(panels), 4.2), squeeze=False)
    for axes, (ylabel, marker, curve) in zip(all_axes[0], panels):
        for label in labels:
            for k, r in enumerate(x for x in results if x["label"] == label):
                steps, success = curve(r)
                axes.plot(steps, success, label=label if k == 0 else None, marker=marker, color=colours[label],
                          alpha=0.9 if k == 0 else 0.5)
        axes.set_xlabel("env steps")
        axes.set_ylabel(ylabel)
        axes.set_ylim(0, 1.02)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
    figure.tight_layout()
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format="png", dpi=120)
    plt.close(figure)


def _curve(metrics: Path):
    """(steps, rolling success averaged over the environments) of a run's metrics.csv."""
    return _mean_by_step(metrics, "rolling_success")


def frozen_curve(run: Path):
    """(steps, mean success as a fraction) of the run's frozen evaluations; empty without any."""
    from .trainer import EVALUATIONS

    return _mean_by_step(run / EVALUATIONS, "success_pct", 0.01) if (run / EVALUATIONS).is_file() else ([], [])


def _mean_by_step(path: Path, column: str, scale: float = 1.0):
    """(sorted steps, the mean of ``column`` times ``scale`` over each step's rows) of a CSV file."""
    by_step = {}
    with open(path, newline="") as stream:
        for row in csv.DictReader(stream):
            by_step.setdefault(int(row["step"]), []).append(float(row[column]) * scale)
    steps = sorted(by_step)
    return steps, [float(np.mean(by_step[s])) for s in steps]


#: colours of the rows other than MERLIN, the Joint Expert and the Expert_i, in order of appearance
_OTHERS = ("tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "black")


def _colours(labels) -> dict:
    """MERLIN red, the Joint Expert blue, the Expert_i in distinct greys, every other label its
    own colour (matplotlib's cycle would start again at MERLIN's and the Joint Expert's)."""
    colours, others = {}, iter(_OTHERS * (1 + len(labels) // len(_OTHERS)))
    for label in labels:
        if label == "MERLIN":
            colours[label] = "tab:red"
        elif label == "Joint Expert":
            colours[label] = "tab:blue"
        elif label.startswith("Expert_") and label[7:].isdigit():
            colours[label] = str(0.25 + 0.5 * ((int(label[7:]) - 1) % 4) / 3)
        else:
            colours[label] = next(others)
    return colours


#: Options in which the runs averaged under one label of the noise figure may differ: the seed,
#: how often they were evaluated, and :data:`IDENTITY_FREE` (their budget is compared on the steps
#: they trained, from ``summary.json``).
SEED_FREE = (*IDENTITY_FREE, "seed", "eval_every", "eval_episodes")

#: the overall figures of an evaluation that the noise figure reports: key -> (heading, digits)
NOISE_FIGURES = {"success_pct": ("success %", 1), "episode_length": ("episode length", 1), "spl": ("SPL", 3)}


def seed_groups(runs: dict) -> dict:
    """``runs`` (label -> a run folder or a list of them) as label -> list of folders, checked:
    a folder given twice, a folder that is not a run (or has no checkpoint), or runs under one
    label that differ in options other than :data:`SEED_FREE` or in the env steps they trained
    (by more than one round of rollouts) raise :class:`~gridnav.errors.GridnavError`."""
    from gridnav.errors import GridnavError

    from .checkpoint import CHECKPOINT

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


def run_noise(scenes, runs: dict, out, *, ratios=(0.0, 0.25, 0.5, 1.0, 1.5, 2.0), samples: int = 50,
              episodes: int = 1000, max_steps: int | None = None, size: int = 64, workers: int = 1, seed: int = 0,
              models: dict | None = None, echo=print) -> dict:
    """Success rate against uniform position noise, as in the paper's Figure 4.

    At each ratio ρ every scene is rendered with ``samples`` views per state whose x, y
    offsets are uniform in ±ρ·α (view 0 stays nominal; the environment draws a random view
    each step), and each run in ``runs`` (label -> a run folder, or a list of run folders of
    one configuration, e.g. its seeds, trained on the scenes in the same order) is evaluated
    on the renders; a label's figures are the mean over its runs with the 95% confidence
    interval (Student's t; none for one run). Renders are cached under ``REPORT/renders/``,
    each evaluation in its run folder (:func:`evaluated`), on the runs' own fixed targets when
    they were trained toward some. Everything that can be checked is checked before the first
    render (:func:`seed_groups`, :func:`check_noise_runs`, the ratios, the report folder), and
    a refusal leaves no report folder. ``models``: label -> the model its runs must be.
    Writes ``noise.md``, ``noise.csv``, ``noise.json`` and ``noise.png``.
    """
    from gridnav.errors import GridnavError
    from gridnav.outputs import check_output_folder, output_folder

    if not ratios or any(not (math.isfinite(r) and r >= 0) for r in ratios):
        raise GridnavError(f"--ratios {','.join(f'{r:g}' for r in ratios)}: the noise ratios must be finite numbers "
                           ">= 0, such as 0,0.5,1")
    groups = seed_groups(runs)
    targets = check_noise_runs(scenes, groups, models or {})
    for label, own in targets.items():
        echo(f"{label}: targets " + ("the runs' own fixed ones, " + "; ".join(
            f"{Path(scene).stem} {', '.join(map(str, t))}" if t else f"{Path(scene).stem} any"
            for scene, t in zip(scenes, own)) if own else "any state (trained on random targets)"))
    out = Path(out)
    check_output_folder(out)
    with output_folder(out):
        return _noise(scenes, groups, out, ratios, samples, episodes, max_steps, size, workers, seed, targets, echo)


def check_noise_runs(scenes, groups: dict, models: dict) -> dict:
    """Refuse, before anything renders, runs the noise figure cannot evaluate: a checkpoint that
    does not load, a run of another model than its label asks for (``models``: label -> model,
    e.g. MERLIN -> merlin), a run trained on another number of scenes, or on a scene other than
    the one given in its place (the training file's recorded scene SHA-256, else its name).
    Returns label -> the runs' fixed targets per scene (None: random targets)."""
    from gridnav.data.dataset import GridFile
    from gridnav.errors import GridnavError
    from gridnav.outputs import file_sha256

    from .checkpoint import load_checkpoint
    from .config import saved_config
    from .evaluate import locate_data

    digests = [file_sha256(scene) for scene in scenes]
    targets = {}
    for label, folders in groups.items():
        for folder in folders:
            checkpoint = load_checkpoint(folder)  # a GridnavError naming the file when it is not a checkpoint
            config = saved_config(checkpoint["config"], str(Path(folder) / "checkpoint.pt"))
            wanted = models.get(label)
            if wanted and config.model != wanted:
                raise GridnavError(f"{folder}: a {config.model} run given as {label} (which takes {wanted} runs); "
                                   f"pass it under its own label, --run 'NAME={folder}'")
            if len(config.data) != len(scenes):
                raise GridnavError(f"{folder}: trained on {len(config.data)} environments but {len(scenes)} scenes "
                                   f"were given; pass the scenes of its training files, in order")
            for i, (scene, path) in enumerate(zip(scenes, locate_data(config.data, folder))):
                try:
                    with GridFile(path) as grid:
                        recorded, name = grid.provenance.get("scene_sha256"), grid.env_name
                except GridnavError:
                    continue  # the training file is not here: nothing to compare the scene with
                if (recorded and recorded != digests[i]) or (not recorded and name != Path(scene).stem):
                    raise GridnavError(f"{scene}: not the scene {folder} was trained on in place {i + 1} ({path}, "
                                       f"environment {name}); pass the scenes of its training files, in order")
            targets.setdefault(label, config.targets)
    return targets


def _noise(scenes, groups, out, ratios, samples, episodes, max_steps, size, workers, seed, targets, echo) -> dict:
    """:func:`run_noise` after its checks: render, evaluate, write."""
    from gridnav.outputs import atomic_outputs
    from gridnav.sim.bundled import rendered
    from gridnav.sim.render_scene import RenderConfig

    from .report import mean_ci

    renders = out / "renders"
    renders.mkdir(parents=True, exist_ok=True)
    rows = []
    for ratio in ratios:
        files = []
        for scene in scenes:
            path = renders / f"{Path(scene).stem}_uniform{ratio:g}_k{samples}.h5"
            rendered(RenderConfig(scene=str(scene), output=str(path), width=size, height=size, samples=samples,
                                  noise="uniform", noise_ratio=ratio, seed=seed, workers=workers),
                     progress=False, echo=echo)
            files.append(str(path))
        for label, folders in groups.items():
            reports = [evaluated(folder, files, episodes=episodes, seed=seed, max_steps=max_steps)
                       for folder in folders]
            row = {"ratio": ratio, "model": label, "runs": len(folders)}
            for key in NOISE_FIGURES:
                figure = mean_ci(report["overall"][key] for report in reports)
                row |= {key: figure["mean"], f"{key}_ci95": figure["ci95"]}
            row |= {"episodes": reports[0]["overall"]["episodes"], "max_steps": reports[0]["max_steps"],
                    "per_run": [{"run": str(folder), **{key: report["overall"][key] for key in NOISE_FIGURES}}
                                for folder, report in zip(folders, reports)]}
            rows.append(row)
            spread = "" if row["success_pct_ci95"] is None else f" ± {row['success_pct_ci95']:.1f}"
            echo(f"noise ratio {ratio:g}: {label} {row['success_pct']:.1f}{spread}% success "
                 f"({len(folders)} run{'s' if len(folders) > 1 else ''})")
    paths = [out / f"noise.{suffix}" for suffix in ("md", "csv", "json")]
    with atomic_outputs(paths) as (md, csv_tmp, json_tmp):
        md.write_text(_noise_markdown(rows, episodes))
        with open(csv_tmp, "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=[key for key in rows[0] if key != "per_run"],
                                    extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        json_tmp.write_text(json.dumps({"scenes": [str(s) for s in scenes],
                                        "runs": {k: [str(f) for f in v] for k, v in groups.items()},
                                        "targets": targets,
                                        "samples": samples, "rows": rows}, indent=2))
    _noise_plot(out / "noise.png", rows)
    return {"rows": rows}


def _noise_markdown(rows, episodes: int) -> str:
    """The note and one table row per label and figure, one column per noise ratio: mean ± 95% CI."""
    from .evaluate import markdown
    from .report import mean_ci_text

    ratios = list(dict.fromkeys(r["ratio"] for r in rows))
    columns = [f"ρ = {ratio:g}" for ratio in ratios]
    lines = []
    for label in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == label]
        for key, (heading, digits) in NOISE_FIGURES.items():
            cells = [mean_ci_text({"mean": r[key], "ci95": r[f"{key}_ci95"]}, digits) for r in mine]
            lines.append({"model (runs)": f"{label} ({mine[0]['runs']})", "figure": heading,
                          **dict(zip(columns, cells))})
    note = (f"Success against uniform position noise of ρ times the grid step; {episodes} episodes per run and "
            "noise level, sampled actions; mean ± 95% confidence interval over a label's runs (Student's t; "
            "one run has none).")
    return note + "\n\n" + markdown(["model (runs)", "figure", *columns], lines)


def _noise_plot(path: Path, rows):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    from gridnav.outputs import atomic_output

    figure, axes = plt.subplots(figsize=(6, 4))
    labels = list(dict.fromkeys(r["model"] for r in rows))
    colours = _colours(labels)
    for label in labels:
        mine = [r for r in rows if r["model"] == label]
        spread = [r["success_pct_ci95"] or 0.0 for r in mine]
        runs = mine[0]["runs"]
        axes.errorbar([100 * r["ratio"] for r in mine], [r["success_pct"] for r in mine],
                      yerr=spread if runs > 1 else None, marker="o", capsize=3, color=colours[label],
                      label=label if runs == 1 else f"{label} ({runs} runs, 95% CI)")
    axes.set_xlabel("uniform position noise (% of the grid step)")
    axes.set_ylabel("success %")
    axes.set_ylim(0, 102)
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format="png", dpi=120)
    plt.close(figure)
