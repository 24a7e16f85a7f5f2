"""The trainer's commands of the ``gridnav`` script: train, evaluate, experiment, plot-policy, demo, drive.

:mod:`gridnav.cli` loads this module only when one of these commands is called or listed, so
the data toolkit never imports the trainer; torch is imported inside each command. The
training options are declared once, from :class:`merlin.config.TrainConfig` (their types,
limits and defaults), and shared by ``train`` and ``experiment``.
"""

import math
import os
from dataclasses import fields
from pathlib import Path

import click

from gridnav.cli import (
    GRID_SOURCE,
    SEED,
    FiniteRange,
    GridSource,
    data_tail,
    existing_file,
    hidden_alias,
    output_path,
)

from .config import CHOICES, HELP, LIMITS, SWITCHES, TrainConfig
from .config import HELP as TRAINING_HELP  # noqa: F401  (public here too: its former home)
from .demo import DemoConfig

#: The training options on the command line and their help (the default is appended from
#: TrainConfig). Every other TrainConfig field is set with --config FILE.
_DEFAULTS = {f.name: f.default for f in fields(TrainConfig)}


def _demo_default(name: str) -> str:
    """'[default: X]' (and '; Y with --quick') from :class:`merlin.demo.DemoConfig`."""
    value = next(f.default for f in fields(DemoConfig) if f.name == name)
    quick = DemoConfig.QUICK.get(name)
    shown = f"{value:,}" if isinstance(value, int) else value
    return f"[default: {shown}" + (f"; {quick:,} with --quick]" if quick is not None else "]")


def _option_type(name):
    if name in CHOICES:
        return click.Choice(CHOICES[name])
    if name == "seed":
        return SEED
    kind, low, high, open_low = LIMITS[name]
    if kind is int:
        return click.IntRange(low, high)
    return FiniteRange(low, high, min_open=open_low)


def training_options(*names):
    """Click options for these TrainConfig fields: types and limits from the config, help with
    its default. Each is None unless given, so a config file's value is not overridden."""

    def decorate(command):
        for name in reversed(names):
            flag = "--" + name.replace("_", "-")
            if name == "targets":
                option = click.option(flag, callback=lambda ctx, param, value: _targets(value),
                                      help=HELP[name])
            elif name == "init_from":  # absolute: the run is resumed and read from anywhere
                option = click.option(flag, type=click.Path(exists=True, path_type=Path),
                                      callback=lambda ctx, param, value: value and str(value.resolve()),
                                      help=HELP[name])
            elif name in SWITCHES:
                option = click.option(f"{flag}/--no-{flag[2:]}", default=None,  # --no-: off over a config file
                                      help=HELP[name])
            else:
                default = _DEFAULTS[name]
                option = click.option(flag, type=_option_type(name),
                                      help=f"{HELP[name]} [default: {default:g}]" if isinstance(default, float)
                                      else f"{HELP[name]} [default: {default}]")
            command = option(command)
        return command

    return decorate


def _targets(value):
    """'0,5,9;*;3' -> [[0, 5, 9], None, [3]]."""
    if value is None:
        return None
    lists = []
    for part in value.split(";"):
        part = part.strip()
        try:
            lists.append(None if part in ("", "*") else [int(v) for v in part.split(",")])
        except ValueError:
            raise click.BadParameter(f"expected state numbers such as '0,5,9;3', got {value!r}") from None
    return lists



DEVICE_HELP = "cpu, cuda (cuda:N) or auto (CUDA when there is one); A3C runs on the CPU, --algo a2c and ppo anywhere."
CACHE_HELP = ("Folder for whole copies of --data URLs, each downloaded once and verified against its checksums "
              "[default: $GRIDNAV_CACHE; unset: read over HTTP with range requests].")


def levels(what: str, example: str):
    """The callback of an option of comma-separated levels (``--ratios``, ``--drift``): a list of
    finite numbers >= 0, else a bad option naming ``what`` they must be."""

    def parse(ctx, param, value):
        try:
            numbers = [float(v) for v in value.split(",")]
        except ValueError:
            raise click.BadParameter(f"expected numbers such as {example}, got {value!r}") from None
        if any(not (math.isfinite(v) and v >= 0) for v in numbers):
            raise click.BadParameter(f"{what} must be finite numbers >= 0, got {value!r}")
        return numbers

    return parse


def _cache(ctx, param, value):
    """--cache DIR: where gridnav.data.remote keeps whole copies of grid files named by URL."""
    if value is not None:
        from gridnav.data.remote import CACHE_ENV

        os.environ[CACHE_ENV] = str(value)
    return value


@click.command(context_settings={"ignore_unknown_options": False},
               short_help="Train MERLIN or the Zhu et al. 2017 baseline with multi-process A3C.")
@data_tail(GridSource(must_exist=False))
@click.option("--data", multiple=True, type=GridSource(must_exist=False),
              help="Grid files, one environment each: --data A.h5 B.h5 ... (or --data repeated).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Run folder to create.")
@click.option("--resume", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Continue the run in this folder from its last checkpoint.")
@click.option("--config", "config_file", type=existing_file, help="Options from a TOML, YAML or JSON file.")
@training_options("model", "algo", "steps", "workers", "envs_per_worker", "seed", "image_size", "max_steps", "t_max",
                  "lr",
                  "lr_schedule", "loss_reduction", "grad_clip", "rmsprop_eps", "optimizer", "shaping", "aux_actions",
                  "imitation", "curriculum_steps", "pretrain_samples", "pretrain_lr", "init_from",
                  "pretrain_rooms", "pretrain_schedule", "pretrain_share",
                  "pretrain_localise", "experts", "gate", "gate_weight",
                  "room_loss", "zhu_heads",
                  "targets", "stop_at_convergence", "log_every",
                  "checkpoint_every", "eval_every", "eval_episodes", "converge_on", "finish_steps",
                  "finish_lr_factor", "ppo_epochs", "ppo_minibatches", "ppo_clip", "gae_lambda")
@click.option("--progress/--no-progress", default=None, help="Progress bar [default: on a terminal].")
@click.option("--cache", type=click.Path(file_okay=False, path_type=Path), callback=_cache,
              help=CACHE_HELP)
@click.option("--device", default="cpu", show_default=True, help=DEVICE_HELP)
def train(more_data, data, out, resume, config_file, progress, cache, device, **options):
    """Train MERLIN or the baseline of Zhu et al. 2017 with multi-process A3C."""
    from .config import config_with_options
    from .trainer import resolve_resume
    from .trainer import train as run

    overrides = {k: v for k, v in options.items() if v is not None}
    files = [p if isinstance(p, str) else str(p.absolute())  # absolute: the run is evaluated from anywhere
             for p in (*data, *more_data)]
    if files:
        overrides["data"] = files
    if resume:
        if out and out != resume:
            raise click.UsageError("--resume continues a run in its own folder; leave out --out")
        config = resolve_resume(resume, overrides)
        out = resume
    else:
        if out is None:
            raise click.UsageError("pass --out RUN/ (a new run folder), or --resume RUN/")
        config = config_with_options(config_file, overrides)
    run(config, out, resume=bool(resume), progress=progress, echo=click.echo, device=device)


@click.command()
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@data_tail()
@click.option("--data", multiple=True, type=GRID_SOURCE,
              help="Grid files in the training order [default: the run's training files].")
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1))
@click.option("--greedy", is_flag=True, help="Take the most likely action instead of sampling.")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--max-steps", type=click.IntRange(1), help="Episode step limit [default: the run's].")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path),
              help="Report path without suffix; .json and .md are written [default: RUN/evaluation, named for the "
                   "options that differ from these defaults, e.g. RUN/evaluation-episodes40].")
@click.option("--replace", is_flag=True,
              help="Replace a report of other options or another checkpoint at the report path (by default it is "
                   "kept, and the new one goes beside it or is refused).")
@click.option("--cache", type=click.Path(file_okay=False, path_type=Path), callback=_cache, help=CACHE_HELP)
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda (cuda:N) or auto.")
def evaluate(run, more_data, data, episodes, greedy, seed, max_steps, out, replace, cache, device):
    """Evaluate a trained run: episode length, success, collisions, SPL, RC accuracy."""
    from gridnav.outputs import check_output, refuse_inputs

    from .evaluate import evaluate as measure
    from .evaluate import markdown_table, planned_identity, report_path, write_report

    files = [str(p) for p in (*data, *more_data)] or None
    planned = planned_identity(run, files, episodes=episodes, greedy=greedy, seed=seed, max_steps=max_steps)
    out, note = report_path(run, planned, out, replace=replace)
    for suffix in (".json", ".md"):
        target = out.with_suffix(suffix)
        refuse_inputs(target, [*data, *more_data, run / "checkpoint.pt"], "--out")
        check_output(target)
    report = measure(run, files, episodes=episodes, greedy=greedy, seed=seed, max_steps=max_steps, device=device)
    write_report(report, out)
    click.echo(markdown_table(report))
    click.echo(f"wrote {out.with_suffix('.json')} and {out.with_suffix('.md')}{note}")


@click.group()
def experiment():
    """The paper's experiments on grid files."""


def _experiment_inputs(command):
    """The files, report folder and config file of an experiment."""
    for option in reversed((
            data_tail(),
            click.option("--data", multiple=True, type=GRID_SOURCE,
                         help="Grid files, one environment each: --data A.h5 B.h5 ..."),
            click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
                         help="Report folder."),
            click.option("--config", "config_file", type=existing_file,
                         help="Training options of every run, from a TOML, YAML or JSON file."),
            click.option("--runs", "runs_dir", type=click.Path(file_okay=False, path_type=Path),
                         help="Folder of the run folders [default: OUT/runs]; reports that name the same "
                              "folder share the runs they have in common (same options and seed)."),
            click.option("--device", default="cpu", show_default=True, help=DEVICE_HELP))):
        command = option(command)
    return command


@experiment.command("table")
@_experiment_inputs
@click.option("--seeds", default=1, show_default=True, type=click.IntRange(1), help="Runs of each model.")
@training_options("algo", "steps", "seed", "workers", "envs_per_worker", "image_size", "max_steps", "t_max", "lr",
                  "lr_schedule", "optimizer", "pretrain_samples", "imitation", "targets", "stop_at_convergence",
                  "eval_every", "eval_episodes", "converge_on", "log_every", "checkpoint_every")
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1),
              help="Evaluation episodes per model and seed, split over the environments.")
def experiment_table(more_data, data, out, config_file, runs_dir, device, seeds, episodes, **options):
    """Train Expert_1..n, the Joint Expert and MERLIN, evaluate each everywhere, tabulate."""
    from .experiment import run_table

    files, base = _experiment_base(data, more_data, config_file, options)
    run_table(files, out, base, seeds=seeds, episodes=episodes, runs=runs_dir, device=device, echo=click.echo)


def _experiment_base(data, more_data, config_file, options):
    """(files, base TrainConfig) of an experiment: the config file, then the options given."""
    from .config import config_with_options

    files = [str(p) for p in (*data, *more_data)]
    if len(files) < 2:
        raise click.UsageError("pass at least two grid files: --data A.h5 B.h5 ...")
    base = config_with_options(config_file, {k: v for k, v in options.items() if v is not None} | {"data": files})
    base.check()
    return files, base


@experiment.command("ablation")
@_experiment_inputs
@click.option("--seeds", default=3, show_default=True, type=click.IntRange(1), help="Runs of each row.")
@training_options("algo", "steps", "seed", "image_size", "max_steps", "pretrain_samples", "imitation", "targets",
                  "stop_at_convergence", "eval_every", "eval_episodes", "converge_on", "log_every", "checkpoint_every")
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1),
              help="Evaluation episodes per run (sampled, and again greedy), split over the environments.")
@click.option("--rows", callback=lambda ctx, param, value: _ablation_rows(value),
              help="Only these rows, by key, comma-separated (e.g. merlin,joint,zhu-norm) [default: all]: "
                   "merlin, no-rc, one-expert, one-expert-no-rc, joint, zhu-norm, oracle, zhu-rc, joint-wide, "
                   "gate-supervised, gate-rc, no-norm, zhu-norm-aux-siamese.")
def experiment_ablation(more_data, data, out, config_file, runs_dir, device, seeds, episodes, rows, **options):
    """MERLIN's parts and Zhu2017's variants on the same footing: mean ± 95% CI over seeds."""
    from .ablation import run_ablation

    files, base = _experiment_base(data, more_data, config_file, options)
    run_ablation(files, out, base, seeds=seeds, episodes=episodes, runs=runs_dir, device=device, rows=rows,
                 echo=click.echo)


def _ablation_rows(value):
    """The row keys of ``--rows`` (None: every row); an unknown key is a bad option."""
    from .ablation import ROW_KEYS

    if value is None:
        return None
    keys = [key.strip() for key in value.split(",") if key.strip()]
    unknown = [key for key in keys if key not in ROW_KEYS]
    if unknown or not keys:
        raise click.BadParameter(f"{', '.join(unknown) or 'no row'}: not a row of the ablation; the rows are "
                                 f"{', '.join(ROW_KEYS)}", param_hint="--rows")
    return keys


@experiment.command("noise")
@click.argument("scenes", nargs=-1, required=True, type=existing_file)
@click.option("--merlin", "merlin_runs", multiple=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A MERLIN run trained on these scenes, in this order (repeat it for more seeds).")
@click.option("--joint", "joint_runs", multiple=True, type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A Joint Expert (zhu2017) run trained on these scenes, in this order (repeatable, as --merlin).")
@click.option("--run", "more_runs", multiple=True, metavar="LABEL=RUN",
              help="Another run trained on these scenes, in this order, under its label, e.g. --run "
                   "'Zhu2017 + LayerNorm=runs/zhu_norm'; runs given under one label are seeds of one "
                   "configuration, reported as their mean ± 95% CI.")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Report folder.")
@click.option("--ratios", default="0,0.25,0.5,1,1.5,2", show_default=True, callback=levels("noise ratios", "0,0.5,1"),
              help="Noise ratios ρ (fractions of the grid step), comma-separated.")
@click.option("--samples", default=50, show_default=True, type=click.IntRange(2), help="Views per state.")
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1))
@click.option("--max-steps", type=click.IntRange(1), help="A tighter time limit [default: the runs'].")
@click.option("--size", default=64, show_default=True, type=click.IntRange(8, 1024), help="Render size (square).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1, 64), help="Rendering processes.")
@click.option("--seed", default=0, show_default=True, type=SEED)
def experiment_noise(scenes, merlin_runs, joint_runs, more_runs, out, ratios, samples, episodes, max_steps, size,
                     workers, seed):
    """Success against uniform position noise for MERLIN and the Joint Expert (Figure 4); several
    runs under one label (their seeds) give its mean and 95% confidence interval."""
    from .experiment import run_noise

    runs = {label: list(folders) for label, folders in (("MERLIN", merlin_runs), ("Joint Expert", joint_runs))
            if folders}
    for item in more_runs:
        label, _, folder = item.partition("=")
        if not label.strip() or not folder:
            raise click.BadParameter(f"expected LABEL=RUN, got {item!r}", param_hint="--run")
        if not Path(folder).is_dir():
            raise click.BadParameter(f"{folder}: no such run folder", param_hint="--run")
        runs.setdefault(label.strip(), []).append(Path(folder))
    if not runs:
        raise click.UsageError("pass --merlin RUN, --joint RUN and/or --run LABEL=RUN (runs trained on the scenes, "
                               "in order)")
    run_noise(list(scenes), runs, out, ratios=ratios, samples=samples, episodes=episodes, max_steps=max_steps,
              size=size, workers=workers, seed=seed, models={"MERLIN": "merlin", "Joint Expert": "zhu2017"},
              echo=click.echo)
    click.echo(f"wrote {out / 'noise.md'}, {out / 'noise.png'}, {out / 'noise.csv'} and {out / 'noise.json'}")


@click.command("plot-policy")
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--data", required=True, type=existing_file, help="The grid file to draw.")
@click.option("--target", type=click.IntRange(0),
              help="The target state [default: the run's own target for this environment; a run trained on "
                   "random targets needs it].")
@click.option("-o", "--output", type=click.Path(path_type=Path), callback=output_path,
              help="The PNG [default: RUN/policy_<target>.png].")
@click.option("--start", type=click.IntRange(0), help="Start of the example episode [default: farthest state].")
@click.option("--greedy", is_flag=True, help="Take the most likely action in the example episode.")
@click.option("--video", type=click.Path(path_type=Path), callback=output_path,
              help="Also write the episode as an MP4: current view | target view | map.")
@click.option("--env-index", type=click.IntRange(0),
              help="The file's position in the run's training files (its room label) [default: by its path, else 0].")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda (cuda:N) or auto.")
def plot_policy(run, data, target, output, start, greedy, video, env_index, seed, device):
    """Draw where a trained policy sends the agent toward a target (the paper's Figure 3)."""
    from gridnav.outputs import refuse_inputs

    from .evaluate import load_run
    from .plot_policy import policy_map, resolve_target, write_outputs

    loaded = load_run(run)
    target, env_index, chosen = resolve_target(run, loaded[0], data, target, env_index)
    output = output or run / f"policy_{target}.png"
    refuse_inputs(output, [data, run / "checkpoint.pt"])
    refuse_inputs(video, [data, run / "checkpoint.pt", output], "--video")
    click.echo(f"{chosen}, environment {env_index}")
    image, states, frames, reached = policy_map(run, data, target, start=start, greedy=greedy, seed=seed,
                                                env_index=env_index, device=device, loaded=loaded)
    write_outputs(image, frames, output, video)
    click.echo(f"wrote {output}" + (f" and {video}" if video else "") + f": episode of {len(states) - 1} actions, "
               + ("reached the target" if reached else "did not reach the target"))


@click.command()
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/demo"),
              show_default=True, help="Folder for the run (OUT/merlin, replaced each time) and the preview.")
@click.option("--data", "data_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("data"),
              show_default=True, help="Folder of the rendered scenes (reused when up to date).")
@click.option("--quick", is_flag=True,
              help=f"A smoke test of about two minutes: {DemoConfig.QUICK['pretrain_samples']:,} pretraining pairs, "
                   f"{DemoConfig.QUICK['steps']:,} steps, {DemoConfig.QUICK['samples']} views per state, "
                   f"{DemoConfig.QUICK['episodes']} episodes.")
@click.option("--scenes", multiple=True, help="Bundled scene names [default: the paper's four rooms].")
@click.option("--steps", type=click.IntRange(1), help=f"Training steps {_demo_default('steps')}.")
@click.option("--pretrain-samples", type=click.IntRange(0),
              help=f"Imitation pretraining pairs before the first step (0: none) {_demo_default('pretrain_samples')}.")
@click.option("--samples", type=click.IntRange(1, 1000), help=f"Views per state {_demo_default('samples')}.")
@click.option("--size", type=click.IntRange(8, 1024), help=f"Render size {_demo_default('size')}.")
@click.option("--image-size", type=_option_type("image_size"), help=f"Model input size {_demo_default('image_size')}.")
@click.option("--targets", type=click.Choice(["random", "central"]),
              help=f"Any state, drawn every episode (the paper's task), or one fixed target per room, its most "
                   f"central state {_demo_default('targets')}.")
@click.option("--episodes", type=click.IntRange(1), help=f"Evaluation episodes {_demo_default('episodes')}.")
@click.option("--workers", type=click.IntRange(1, 64), help=f"Processes {_demo_default('workers')}.")
@click.option("--seed", type=SEED, help=_demo_default("seed"))
def demo(out, data_dir, quick, scenes, **options):
    """The main job on bundled defaults: render the paper's four rooms, train MERLIN on the paper's task, evaluate."""
    from .demo import run_demo

    changes = {k: v for k, v in options.items() if v is not None}
    changes.update(out=out, data=data_dir)
    if scenes:
        changes["scenes"] = list(scenes)
    config = DemoConfig.quick(**changes) if quick else DemoConfig(**changes)
    run_demo(config, echo=click.echo)


@click.command()
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--scene", required=True, type=existing_file,
              help="The MuJoCo scene the run's grid file was rendered from.")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Report folder (drive.json, drive.md, drive.png; drive.mp4 with --video).")
@click.option("--episodes", default=20, show_default=True, type=click.IntRange(1, 10_000),
              help="Drives per drift level.")
@click.option("--drift", default="0,1,2", show_default=True, callback=levels("drift levels", "0,1,2"),
              help="Drift levels, comma-separated: each scales every actuation error (0 exact, 1 the defaults).")
@click.option("--greedy", is_flag=True, help="Take the most likely action instead of sampling.")
@click.option("--env-index", type=click.IntRange(0),
              help="The scene's position in the run's training files [default: by name].")
@click.option("--start", type=click.IntRange(0), help="Start state [default: a random one that reaches the target].")
@click.option("--target", type=click.IntRange(0),
              help="Target state [default: one of the run's own targets for this environment, else any state].")
@click.option("--any-target", is_flag=True,
              help="Draw each target from every state, even for a run trained toward fixed targets.")
@click.option("--pos-tolerance", type=FiniteRange(min=0, min_open=True), help="Metres [default: α/2].")
@click.option("--yaw-tolerance", default=45.0, show_default=True, type=FiniteRange(0, 180), help="Degrees.")
@click.option("--max-steps", type=click.IntRange(1), help="Action limit [default: the run's t_lm].")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--video", is_flag=True, help="Also write drive.mp4: live view | target view | map, a frame an action.")
@click.option("--video-drives", default=5, show_default=True, type=click.IntRange(1),
              help="With --video: the first N drives of every drift level.")
@hidden_alias("--env", "env_index", type=click.IntRange(0))
def drive(run, scene, out, episodes, drift, greedy, env_index, start, target, any_target, pos_tolerance,
          yaw_tolerance, max_steps, seed, video, video_drives):
    """Drive a trained policy in the live MuJoCo scene, with actuation error (the paper's live run)."""
    from .drive import run_drive

    run_drive(run, scene, out, episodes=episodes, drift=drift, seed=seed, greedy=greedy, env=env_index, start=start,
              target=target, any_target=any_target, pos_tolerance=pos_tolerance, yaw_tolerance=yaw_tolerance,
              max_steps=max_steps, video=video_drives if video else 0, echo=click.echo)
    click.echo((out / "drive.md").read_text())
