"""The ``gridnav`` command line. Each command parses its options and calls one library function.

Heavy modules (numpy, h5py, OpenCV, MuJoCo, torch) are imported inside the commands, so
``gridnav --help`` starts at once.

The error boundary (:class:`GridnavGroup`): expected errors
(:class:`gridnav.errors.GridnavError`) become one ``Error:`` line and exit status 1; bad
options exit 2 (click); any other exception, from a library gridnav could not foresee
(h5py, OpenCV, torch, csv, codecs, the operating system), becomes one line too, with the
traceback only under ``--debug`` or ``GRIDNAV_DEBUG=1``. SIGINT and SIGTERM unwind the
command (temporaries are removed) and exit 130 and 143.
"""

import json
import math
import os
import sys
from pathlib import Path

import click

from . import __version__
from .errors import GridnavError


def _debug(ctx) -> bool:
    return bool(ctx.find_root().params.get("debug")) or _debug_env()


class GridnavGroup(click.Group):
    """A click group that is gridnav's one error boundary (see the module docstring)."""

    def invoke(self, ctx):
        from .outputs import handle_signals, hold_until_exit

        with handle_signals():
            try:
                return self._invoke(ctx)
            except BaseException as error:  # noqa: B036 -- held, then re-raised unchanged
                hold_until_exit(error)
                raise

    def _invoke(self, ctx):
        from .outputs import Interrupted, interrupted

        try:
            result = super().invoke(ctx)
            if interrupted() is not None:  # a signal whose exception a library callback swallowed
                raise Interrupted(interrupted())
            return result
        except GridnavError as error:
            raise click.ClickException(str(error)) from None
        except (click.exceptions.ClickException, click.exceptions.Exit, click.exceptions.Abort):
            raise
        except Interrupted as error:
            click.echo(f"Error: {error}; temporaries removed, no output was left half-written", err=True)
            ctx.exit(128 + error.signum)
        except KeyboardInterrupt:
            click.echo("Error: interrupted; temporaries removed, no output was left half-written", err=True)
            ctx.exit(130)
        except Exception as error:
            if _debug(ctx):
                raise
            from .errors import describe

            message = describe(error)
            if message.startswith("unexpected"):
                message += " (run with --debug for the traceback)"
            raise click.ClickException(message) from None


def _or_unknown(value, unit: str) -> str:
    return "unknown" if value is None else f"{value:g} {unit}"


def _invocation() -> dict:
    """The command and its resolved options, for a file's provenance."""
    ctx = click.get_current_context()
    return {"command": ctx.command_path, "options": {k: str(v) for k, v in ctx.params.items()},
            "gridnav": __version__}


def _output_path(ctx, param, value):
    """An output path: its folder must exist, and it must not be a folder itself."""
    if value is None:
        return value
    path = Path(value)
    if path.is_dir():
        raise click.BadParameter(f"{path} is a folder; give a file name such as {path / 'out.h5'}")
    if not path.parent.is_dir():
        raise click.BadParameter(f"the folder {path.parent} does not exist; create it first")
    return path


class FiniteRange(click.FloatRange):
    """A float option in a range that also refuses NaN and infinities (which pass range checks)."""

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


existing_file = click.Path(exists=True, dir_okay=False, path_type=Path)
#: Seeds: what numpy, torch and the file format all take.
SEED = click.IntRange(0, 2**31 - 1)


@click.group(cls=GridnavGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="gridnav")
@click.option("--debug", is_flag=True, help="Show the traceback of an unexpected error (also GRIDNAV_DEBUG=1).")
def main(debug):
    """Offline grid environments for multi-environment visual navigation (MERLIN).

    Grid files follow the HDF5 schema v1 documented in data/README.md.
    """


def console():
    """The ``gridnav`` script: :func:`main`, then an exit that skips HDF5's own clean-up when a
    failed write (a full disk) left the library with a file it cannot close, which would
    otherwise crash the interpreter on the way out."""
    from . import outputs

    outputs._hdf5["console"] = True
    if not _debug_env():
        sys.unraisablehook = outputs.quiet_unraisable
        sys.excepthook = outputs.quiet_excepthook
    code = 0
    try:
        main()
    except SystemExit as exit:
        code = exit.code if isinstance(exit.code, int) else (0 if exit.code is None else 1)
    if outputs.hdf5_unclosed(failed=code != 0):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def _debug_env() -> bool:
    return os.environ.get("GRIDNAV_DEBUG", "") not in ("", "0") or "--debug" in sys.argv[1:2]


@main.command()
@click.argument("file", type=existing_file)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(file, as_json):
    """Summarise a grid file: environment, states, views, grid step, noise, size."""
    from .summary import summary

    facts = summary(file)
    if as_json:
        click.echo(json.dumps(facts, indent=2))
        return
    noise = facts["noise"]
    noise_text = noise["model"] if noise["model"] == "none" else (
        f"{noise['model']}, ratio {noise['ratio']:g} of the step, yaw {noise['yaw_deg']:g} deg, seed {noise['seed']}")
    camera = facts["camera"]
    rows = [
        ("environment", f"{facts['env_name']} ({facts['source']})"),
        ("schema", f"{facts['schema']} {facts['schema_version']}, written by gridnav {facts['created_with']}"),
        ("states", f"{facts['states']} ({facts['cells']} cells x 4 rotations)"),
        ("views", f"{facts['views_per_state']} per state, {facts['valid_views']} valid, "
                  f"{facts['image_width']}x{facts['image_height']} RGB{', depth' if facts['depth'] else ''}"),
        ("grid step", f"{facts['grid_step_m']:g} m"),
        ("noise", noise_text),
        ("camera", f"fovy {_or_unknown(camera['fovy_deg'], 'deg')}, height {_or_unknown(camera['height_m'], 'm')}, "
                   f"{'undistorted' if camera['undistorted'] else 'distorted'}"),
        ("file size", f"{facts['file_size_bytes'] / 2**20:.2f} MiB"),
    ]
    click.echo(str(file))
    for name, value in rows:
        click.echo(f"  {name:<13} {value}")


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
def validate(files):
    """Check grid files against schema v1; exit 1 if any problem is found."""
    from .validate import validate as check

    from .errors import describe

    failed = 0
    for path in files:
        try:
            problems = check(path)
        except Exception as error:  # anything else: reported for this file, and the next files still checked
            problems = [describe(error)]
        if problems:
            failed += 1
            for problem in problems:
                click.echo(f"{path}: {problem}")
        else:
            click.echo(f"{path}: valid")
    if failed:
        click.echo(f"{failed} of {len(files)} files have problems", err=True)
        sys.exit(1)


@main.command()
@click.argument("file", type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=_output_path,
              help="The PNG to write.")
@click.option("--cell-px", type=click.IntRange(4, 200),
              help="Size of a grid cell on the map, in pixels (default: fit the map in about 420 pixels).")
@click.option("--states", "rows", default=6, show_default=True, type=click.IntRange(1, 64),
              help="How many states the contact sheet shows.")
@click.option("--views", "columns", default=4, show_default=True, type=click.IntRange(1, 64),
              help="How many views of each state it shows.")
def preview(file, output, cell_px, rows, columns):
    """Draw a top-down map of the states and moves beside a contact sheet of views."""
    from .preview import write_preview

    height, width, _ = write_preview(file, output, cell_px=cell_px, rows=rows, columns=columns)
    click.echo(f"wrote {output} ({width}x{height})")


@main.command()
@click.argument("file", type=existing_file)
@click.option("--format", "fmt", type=click.Choice(["zhu2017"]), required=True,
              help="zhu2017: the scene dumps of Zhu et al. 2017 (see data/README.md).")
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=_output_path)
def export(file, fmt, output):
    """Write a grid file in another format."""
    from .zhu2017 import export_zhu

    export_zhu(file, output)
    click.echo(f"wrote {output} ({fmt})")


@main.command("import-zhu", short_help="Read a Zhu et al. 2017 scene dump into a grid file.")
@click.argument("file", type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=_output_path)
@click.option("--env-name", help="Environment name (default: the file's stem).")
@click.option("--grid-step", type=FiniteRange(min=0, min_open=True),
              help="Grid step in metres (default: the smallest spacing of the locations).")
@click.option("--source", "source_kind", type=click.Choice(["sim", "real"]), default="sim", show_default=True)
@click.option("--fovy", type=FiniteRange(1, 179), help="Vertical field of view in degrees [default: unknown].")
@click.option("--camera-height", type=FiniteRange(min=0, min_open=True),
              help="Camera height in metres [default: unknown].")
def import_zhu(file, output, env_name, grid_step, source_kind, fovy, camera_height):
    """Read a Zhu et al. 2017 scene dump into a schema v1 grid file."""
    from .zhu2017 import import_zhu as convert

    fovy = float("nan") if fovy is None else fovy  # NaN: unknown, as the schema says
    camera_height = float("nan") if camera_height is None else camera_height
    result = convert(file, output, env_name=env_name, grid_step=grid_step, source_kind=source_kind,
                     fovy_deg=fovy, camera_height_m=camera_height, invocation=_invocation())
    note = ""
    if result["distance_mismatches"]:
        note = (f"; warning: the dump's shortest_path_distance differs from a breadth-first search of its graph "
                f"in {result['distance_mismatches']} entries, the search's values were written")
    click.echo(f"wrote {output}: {result['states']} states, grid step {result['grid_step_m']:g} m{note}")


def _size(ctx, param, value):
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 128x128, got {value!r}") from None
    if not (1 <= width <= 8192 and 1 <= height <= 8192):
        raise click.BadParameter(f"width and height must be 1..8192, got {value!r}")
    return width, height


def _shard(ctx, param, value):
    if value is None:
        return None
    try:
        index, count = (int(v) for v in value.split("/"))
    except ValueError:
        raise click.BadParameter(f"expected I/N such as 2/8, got {value!r}") from None
    if not 1 <= index <= count:
        raise click.BadParameter(f"expected I/N with 1 <= I <= N, got {value!r}")
    return index - 1, count


@main.command("render-scene")
@click.argument("scene", type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=_output_path,
              help="The grid file to write (a part file with --shard).")
@click.option("--grid-step", type=FiniteRange(min=0, min_open=True),
              help="Grid step α in metres [default: the scene's gridnav_grid_step, else 0.5].")
@click.option("--size", default="128x128", show_default=True, callback=_size, help="Image size WIDTHxHEIGHT.")
@click.option("--samples", default=5, show_default=True, type=click.IntRange(1, 1000),
              help="Views per state K: view 0 nominal, the others noisy.")
@click.option("--noise", type=click.Choice(["none", "gaussian", "uniform"]), default="gaussian", show_default=True,
              help="gaussian: offsets from N(0, (αρ)²); uniform: from U(-αρ, αρ).")
@click.option("--noise-ratio", default=0.1, show_default=True, type=FiniteRange(min=0), help="ρ.")
@click.option("--yaw-noise", default=0.0, show_default=True, type=FiniteRange(min=0),
              help="Yaw noise in degrees (standard deviation or half-width).")
@click.option("--camera-height", type=FiniteRange(min=0, min_open=True),
              help="Camera height in metres [default: the scene's gridnav_camera_height, else 0.3].")
@click.option("--fovy", default=60.0, show_default=True, type=FiniteRange(1, 179),
              help="Vertical field of view in degrees.")
@click.option("--robot-radius", default=0.18, show_default=True, type=FiniteRange(min=0, min_open=True),
              help="Robot radius in metres (free space and clear moves).")
@click.option("--robot-height", default=0.40, show_default=True, type=FiniteRange(min=0.05),
              help="Robot height in metres: obstacles above it do not block.")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--gl", type=click.Choice(["auto", "egl", "osmesa"]), default="auto", show_default=True,
              help="Headless GL backend; auto tries EGL, then OSMesa (MUJOCO_GL, when set, wins).")
@click.option("--shadows/--no-shadows", default=False, show_default=True,
              help="Shadows, with a 256 shadow map (MuJoCo's default 4096 is far slower on software GL).")
@click.option("--depth", is_flag=True, help="Also store depth images (metres).")
@click.option("--workers", default=1, show_default=True, type=click.IntRange(1, 256),
              help="Rendering processes.")
@click.option("--shard", callback=_shard, help="Render only part I of N (1-based) into a part file for `merge`.")
@click.option("--floor-geom", help="Name of the floor geom [default: the one plane, or the geom named 'floor'].")
@click.option("--env-name", help="Environment name [default: the scene file's stem].")
@click.option("--max-states", default=40_000, show_default=True, type=click.IntRange(1),
              help="Refuse, before planning, a floor whose grid could hold more states (4 per cell).")
@click.option("--progress/--no-progress", default=None, help="Progress bar [default: on a terminal].")
def render_scene(scene, output, size, progress, **options):
    """Render a MuJoCo scene into a grid environment file of noisy grid viewpoints."""
    from .render_scene import RenderConfig, render_scene as run

    config = RenderConfig(scene=str(scene), output=str(output), width=size[0], height=size[1], **options)
    run(config, progress=progress, echo=click.echo)


@main.command()
@click.argument("parts", nargs=-1, required=True, type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=_output_path)
def merge(parts, output):
    """Merge the part files of `render-scene --shard` into one grid file."""
    from .render_scene import merge_parts

    merge_parts(parts, output, echo=click.echo)


def _pair(ctx, param, value):
    if value is None:
        return None
    try:
        x, y = (float(v) for v in value.replace(",", " ").split())
    except ValueError:
        raise click.BadParameter(f"expected two numbers 'X Y' or 'X,Y', got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise click.BadParameter(f"expected two finite numbers, got {value!r}")
    return x, y


@main.command("import-real")
@click.argument("folder", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=_output_path,
              help="The grid file to write; the coverage report goes beside it as NAME.coverage.json.")
@click.option("--grid-step", required=True, type=FiniteRange(min=0, min_open=True),
              help="Grid step α in metres at which the photos were taken.")
@click.option("--pattern", help='Filename template such as "{x}_{y}_{yaw}.jpg" (also {k}, a shot index).')
@click.option("--poses", type=existing_file, help="Pose manifest CSV with columns image, x, y, yaw (m, deg).")
@click.option("--units", type=click.Choice(["cells", "m"]), default="cells", show_default=True,
              help="Pattern x, y: grid indices or metres.")
@click.option("--yaw-units", type=click.Choice(["deg", "index"]), default="deg", show_default=True,
              help="Pattern yaw: degrees or a rotation index 0..3.")
@click.option("--origin", default="0 0", show_default=True, callback=_pair,
              help="World x, y in metres of cell (0, 0).")
@click.option("--pos-tolerance", type=FiniteRange(min=0), help="Metres from the cell centre [default: α/4].")
@click.option("--yaw-tolerance", default=20.0, show_default=True, type=FiniteRange(0, 45),
              help="Degrees from the rotation.")
@click.option("--calibration", type=existing_file, help="ROS camera_info YAML: undistort the photos.")
@click.option("--size", default="128x128", show_default=True, callback=_size,
              help="Stored image size WIDTHxHEIGHT (centre crop to its aspect, then resize).")
@click.option("--blocked", type=existing_file, help="Blocked moves, one 'i0 j0 i1 j1' per line.")
@click.option("--occupancy", type=existing_file, help="Occupancy map: a ROS map_server YAML, or an image.")
@click.option("--occupancy-resolution", type=FiniteRange(min=0, min_open=True),
              help="Metres per pixel of an occupancy image.")
@click.option("--occupancy-origin", callback=_pair, help="World x, y of an occupancy image's bottom-left corner.")
@click.option("--require-all-rotations", is_flag=True, help="Fail when a photographed cell lacks a rotation.")
@click.option("--strict", is_flag=True, help="Fail when any file is rejected.")
@click.option("--env-name", help="Environment name [default: the folder's name].")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1, 64), help="Decoding threads.")
@click.option("--max-photo-megapixels", default=64.0, show_default=True, type=FiniteRange(min=0, min_open=True),
              help="Reject photos whose header declares more pixels, before decoding them.")
@click.option("--max-cells", default=1_000_000, show_default=True, type=click.IntRange(1),
              help="Refuse photographed cells spread over a larger grid (a pose typo would ask for gigabytes).")
def import_real(folder, output, size, poses, calibration, blocked, occupancy, **options):
    """Import a folder of robot photos taken at grid positions into a grid file."""
    from .real import ImportConfig, import_real as run

    config = ImportConfig(folder=str(folder), output=str(output), width=size[0], height=size[1],
                          poses=poses and str(poses), calibration=calibration and str(calibration),
                          blocked=blocked and str(blocked), occupancy=occupancy and str(occupancy), **options)
    run(config, echo=click.echo)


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


@main.command(context_settings={"ignore_unknown_options": False})
@click.argument("more_data", nargs=-1, type=click.Path(path_type=Path), metavar="[FILES]...")
@click.option("--data", multiple=True, type=click.Path(path_type=Path),
              help="Grid files, one environment each: --data A.h5 B.h5 ... (or --data repeated).")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Run folder to create.")
@click.option("--resume", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="Continue the run in this folder from its last checkpoint.")
@click.option("--config", "config_file", type=existing_file, help="Options from a TOML, YAML or JSON file.")
@click.option("--model", type=click.Choice(["merlin", "zhu2017"]), help="[default: merlin]")
@click.option("--steps", type=click.IntRange(1), help="Environment steps, all workers together [default: 100000].")
@click.option("--workers", type=click.IntRange(1, 64), help="A3C worker processes [default: 2].")
@click.option("--envs-per-worker", type=click.IntRange(1, 256), help="Episodes a worker steps in lockstep; 1 is classic A3C [default: 16].")
@click.option("--seed", type=SEED, help="[default: 0]")
@click.option("--image-size", type=click.IntRange(36, 512), help="Input size of the views [default: 64].")
@click.option("--max-steps", type=click.IntRange(1), help="Episode step limit t_lm [default: 200].")
@click.option("--t-max", type=click.IntRange(1), help="n-step return length [default: 5].")
@click.option("--lr", type=FiniteRange(min=0, min_open=True), help="Learning rate [default: 7e-4].")
@click.option("--lr-schedule", type=click.Choice(["linear", "constant"]),
              help="constant: independent of the budget; linear: decayed to 0 over --steps [default: constant].")
@click.option("--loss-reduction", type=click.Choice(["sum", "mean"]),
              help="The loss over a rollout batch's samples [default: sum].")
@click.option("--grad-clip", type=FiniteRange(min=0, min_open=True), help="Gradient-norm clip [default: 40].")
@click.option("--rmsprop-eps", type=FiniteRange(min=0, min_open=True), help="RMSprop's eps [default: 0.1].")
@click.option("--optimizer", type=click.Choice(["rmsprop", "adam"]), help="[default: rmsprop]")
@click.option("--shaping", type=FiniteRange(min=0),
              help="Potential-based reward shaping from the shortest path, w·(d(s) − γ·d(s')); 0: the paper's "
                   "reward [default: 0].")
@click.option("--aux-actions", type=FiniteRange(min=0),
              help="Weight of an auxiliary next-best-action loss; 0: none, as in the paper [default: 0].")
@click.option("--experts", type=click.IntRange(0), help="MERLIN experts, 0 for one per environment [default: 0].")
@click.option("--room-loss", type=click.Choice(["paper", "cross_entropy"]), help="[default: paper]")
@click.option("--zhu-heads", type=click.Choice(["shared", "per-env"]), help="zhu2017 heads [default: shared].")
@click.option("--targets", callback=lambda ctx, param, value: _targets(value),
              help='Fixed target states per environment, e.g. "0,5,9;3" (";" between environments, "*" for any).')
@click.option("--stop-at-convergence", is_flag=True, default=None, help="End when every environment has converged.")
@click.option("--log-every", type=click.IntRange(1), help="Steps between metrics rows and checkpoints [default: 2000].")
@click.option("--progress/--no-progress", default=None, help="Progress bar [default: on a terminal].")
def train(more_data, data, out, resume, config_file, progress, **options):
    """Train MERLIN or the Zhu et al. 2017 baseline with multi-process A3C."""
    from merlin.config import config_from_dict, read_config_file
    from merlin.trainer import resolve_resume, train as run

    overrides = {k: v for k, v in options.items() if v is not None}
    files = [str(p.absolute()) for p in (*data, *more_data)]  # absolute: the run is evaluated from anywhere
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
        values = read_config_file(config_file) if config_file else {}
        values.update(overrides)
        config = config_from_dict(values, str(config_file or "the command line"))
    run(config, out, resume=bool(resume), progress=progress, echo=click.echo)


@main.command()
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.argument("more_data", nargs=-1, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                metavar="[FILES]...")
@click.option("--data", multiple=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Grid files in the training order [default: the run's training files].")
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1))
@click.option("--greedy", is_flag=True, help="Take the most likely action instead of sampling.")
@click.option("--seed", default=0, show_default=True, type=SEED)
@click.option("--max-steps", type=click.IntRange(1), help="Episode step limit [default: the run's].")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path),
              help="Report path without suffix; .json and .md are written [default: RUN/evaluation].")
def evaluate(run, more_data, data, episodes, greedy, seed, max_steps, out):
    """Evaluate a trained run: episode length, success, collisions, SPL, RC accuracy."""
    from merlin.evaluate import evaluate as measure, markdown_table, write_report

    from .outputs import refuse_inputs

    out = out or run / "evaluation"
    for suffix in (".json", ".md"):
        refuse_inputs(Path(out).with_suffix(suffix), [*data, *more_data, run / "checkpoint.pt"], "--out")
    report = measure(run, [str(p) for p in (*data, *more_data)] or None, episodes=episodes, greedy=greedy,
                     seed=seed, max_steps=max_steps)
    write_report(report, out)
    click.echo(markdown_table(report))
    click.echo(f"wrote {Path(out).with_suffix('.json')} and {Path(out).with_suffix('.md')}")


@main.group()
def experiment():
    """The paper's experiments on grid files."""


@experiment.command("table")
@click.argument("more_data", nargs=-1, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                metavar="[FILES]...")
@click.option("--data", multiple=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Grid files, one environment each: --data A.h5 B.h5 ...")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Report folder.")
@click.option("--config", "config_file", type=existing_file, help="Training options from a TOML, YAML or JSON file.")
@click.option("--steps", type=click.IntRange(1), help="Env steps per model and seed [default: the trainer's, 100000].")
@click.option("--seeds", default=1, show_default=True, type=click.IntRange(1), help="Runs of each model.")
@click.option("--seed", type=SEED, help="First seed [default: 0].")
@click.option("--workers", type=click.IntRange(1, 64), help="A3C workers per run [default: 2].")
@click.option("--envs-per-worker", type=click.IntRange(1, 256))
@click.option("--image-size", type=click.IntRange(36, 512))
@click.option("--max-steps", type=click.IntRange(1), help="t_lm, in training and evaluation [default: 200].")
@click.option("--t-max", type=click.IntRange(1), help="n-step return length [default: 5].")
@click.option("--lr", type=FiniteRange(min=0, min_open=True), help="Learning rate [default: 7e-4].")
@click.option("--lr-schedule", type=click.Choice(["linear", "constant"]), help="[default: constant]")
@click.option("--optimizer", type=click.Choice(["rmsprop", "adam"]), help="[default: rmsprop]")
@click.option("--targets", callback=lambda ctx, param, value: _targets(value),
              help='Fixed target states per environment, in training and evaluation, e.g. "0,5;3;*".')
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1),
              help="Evaluation episodes per model and seed, split over the environments.")
def experiment_table(more_data, data, out, config_file, seeds, episodes, **options):
    """Train Expert_1..n, the Joint Expert and MERLIN, evaluate each everywhere, tabulate."""
    from merlin.experiment import run_table

    files, base = _experiment_base(data, more_data, config_file, options)
    run_table(files, out, base, seeds=seeds, episodes=episodes, echo=click.echo)


def _experiment_base(data, more_data, config_file, options):
    """(files, base TrainConfig) of an experiment: the config file, then the options given."""
    from merlin.config import config_from_dict, read_config_file

    files = [str(p) for p in (*data, *more_data)]
    if len(files) < 2:
        raise click.UsageError("pass at least two grid files: --data A.h5 B.h5 ...")
    values = read_config_file(config_file) if config_file else {}
    values.update({k: v for k, v in options.items() if v is not None})
    values["data"] = files
    base = config_from_dict(values, str(config_file or "the command line"))
    base.check()
    return files, base


@experiment.command("ablation")
@click.argument("more_data", nargs=-1, type=click.Path(exists=True, dir_okay=False, path_type=Path),
                metavar="[FILES]...")
@click.option("--data", multiple=True, type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="Grid files, one environment each: --data A.h5 B.h5 ...")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Report folder.")
@click.option("--config", "config_file", type=existing_file,
              help="Training options of every row, from a TOML, YAML or JSON file.")
@click.option("--steps", type=click.IntRange(1), help="Env steps per row and seed [default: the trainer's, 100000].")
@click.option("--seeds", default=3, show_default=True, type=click.IntRange(1), help="Runs of each row.")
@click.option("--seed", type=SEED, help="First seed [default: 0].")
@click.option("--image-size", type=click.IntRange(36, 512))
@click.option("--max-steps", type=click.IntRange(1), help="t_lm, in training and evaluation [default: 200].")
@click.option("--targets", callback=lambda ctx, param, value: _targets(value),
              help='Fixed target states per environment [default: a random target every episode, the paper\'s task].')
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1),
              help="Evaluation episodes per run (sampled, and again greedy), split over the environments.")
@click.option("--stop-at-convergence", is_flag=True, default=None,
              help="End each run when every environment has converged (--steps is then the most a run gets).")
def experiment_ablation(more_data, data, out, config_file, seeds, episodes, **options):
    """MERLIN's parts and Zhu2017's variants on the same footing: mean ± 95% CI over seeds."""
    from merlin.ablation import run_ablation

    files, base = _experiment_base(data, more_data, config_file, options)
    run_ablation(files, out, base, seeds=seeds, episodes=episodes, echo=click.echo)


@experiment.command("noise")
@click.argument("scenes", nargs=-1, required=True, type=existing_file)
@click.option("--merlin", "merlin_run", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A MERLIN run trained on these scenes, in this order.")
@click.option("--joint", "joint_run", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A Joint Expert (zhu2017) run trained on these scenes, in this order.")
@click.option("--out", required=True, type=click.Path(file_okay=False, path_type=Path), help="Report folder.")
@click.option("--ratios", default="0,0.25,0.5,1,1.5,2", show_default=True,
              help="Noise ratios ρ (fractions of the grid step), comma-separated.")
@click.option("--samples", default=50, show_default=True, type=click.IntRange(2), help="Views per state.")
@click.option("--episodes", default=1000, show_default=True, type=click.IntRange(1))
@click.option("--max-steps", type=click.IntRange(1), help="A tighter time limit [default: the runs'].")
@click.option("--size", default=64, show_default=True, type=click.IntRange(8, 1024), help="Render size (square).")
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1, 64), help="Rendering processes.")
@click.option("--seed", default=0, show_default=True, type=SEED)
def experiment_noise(scenes, merlin_run, joint_run, out, ratios, samples, episodes, max_steps, size, workers, seed):
    """Success against uniform position noise for MERLIN and the Joint Expert (Figure 4)."""
    from merlin.experiment import run_noise

    runs = {label: run for label, run in (("MERLIN", merlin_run), ("Joint Expert", joint_run)) if run}
    if not runs:
        raise click.UsageError("pass --merlin RUN and/or --joint RUN (runs trained on the scenes, in order)")
    try:
        levels = [float(v) for v in ratios.split(",")]
    except ValueError:
        raise click.BadParameter(f"expected numbers such as 0,0.5,1, got {ratios!r}", param_hint="--ratios") from None
    run_noise(list(scenes), runs, out, ratios=levels, samples=samples, episodes=episodes, max_steps=max_steps,
              size=size, workers=workers, seed=seed, echo=click.echo)
    click.echo(f"wrote {out / 'noise.png'}, {out / 'noise.csv'} and {out / 'noise.json'}")


@main.command("plot-policy")
@click.argument("run", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option("--data", required=True, type=existing_file, help="The grid file to draw.")
@click.option("--target", required=True, type=click.IntRange(0), help="The target state.")
@click.option("-o", "--output", type=click.Path(path_type=Path), callback=_output_path,
              help="The PNG [default: RUN/policy_<target>.png].")
@click.option("--start", type=click.IntRange(0), help="Start of the example episode [default: farthest state].")
@click.option("--greedy", is_flag=True, help="Take the most likely action in the example episode.")
@click.option("--video", type=click.Path(path_type=Path), callback=_output_path,
              help="Also write the episode as an MP4: current view | target view | map.")
@click.option("--env-index", type=click.IntRange(0), help="Room label of the file [default: its training position].")
@click.option("--seed", default=0, show_default=True, type=SEED)
def plot_policy(run, data, target, output, start, greedy, video, env_index, seed):
    """Draw where a trained policy sends the agent toward a target (the paper's Figure 3)."""
    from merlin.plot_policy import policy_map, write_outputs

    from .outputs import refuse_inputs

    output = output or run / f"policy_{target}.png"
    refuse_inputs(output, [data, run / "checkpoint.pt"])
    refuse_inputs(video, [data, run / "checkpoint.pt", output], "--video")
    image, states, frames, reached = policy_map(run, data, target, start=start, greedy=greedy, seed=seed,
                                                env_index=env_index)
    write_outputs(image, frames, output, video)
    click.echo(f"wrote {output}" + (f" and {video}" if video else "") + f": episode of {len(states) - 1} actions, "
               + ("reached the target" if reached else "did not reach the target"))


@main.command()
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), default=Path("data"),
              show_default=True, help="Folder for the rendered files.")
@click.option("--scenes", multiple=True, help="Bundled scene names [default: the paper's four rooms].")
@click.option("--size", type=click.IntRange(8, 1024), default=64, show_default=True, help="View size in pixels.")
@click.option("--samples", type=click.IntRange(1, 1000), default=5, show_default=True, help="Views per state.")
@click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True, help="Rendering processes.")
@click.option("--seed", type=SEED, default=0, show_default=True)
def data(out, scenes, size, samples, workers, seed):
    """Render the bundled scenes at their defaults (skipped when up to date)."""
    from .bundled import PAPER_SCENES, render_bundled

    render_bundled(out, scenes or PAPER_SCENES, size=size, samples=samples, workers=workers, seed=seed,
                   echo=click.echo)


@main.command()
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), default=Path("runs/demo"),
              show_default=True, help="Folder for the run (OUT/merlin, replaced each time) and the preview.")
@click.option("--data", "data_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("data"),
              show_default=True, help="Folder of the rendered scenes (reused when up to date).")
@click.option("--quick", is_flag=True, help="A smoke test of a minute or two: 150,000 steps, 3 views per state, 200 episodes.")
@click.option("--scenes", multiple=True, help="Bundled scene names [default: the paper's four rooms].")
@click.option("--steps", type=click.IntRange(1), help="Training steps [default: 1,000,000; 150,000 with --quick].")
@click.option("--samples", type=click.IntRange(1, 1000), help="Views per state [default: 5; 3 with --quick].")
@click.option("--size", type=click.IntRange(8, 1024), help="Render size [default: 64].")
@click.option("--image-size", type=click.IntRange(36, 512), help="Model input size [default: 48].")
@click.option("--targets", type=click.Choice(["central", "random"]),
              help="One fixed target per room, its most central state, or any state [default: central].")
@click.option("--episodes", type=click.IntRange(1), help="Evaluation episodes [default: 1000; 200 with --quick].")
@click.option("--workers", type=click.IntRange(1, 64), help="Processes [default: 2].")
@click.option("--seed", type=SEED, help="[default: 0]")
def demo(out, data_dir, quick, scenes, **options):
    """The main job on bundled defaults: render the paper's four rooms, train MERLIN, evaluate."""
    from .demo import DemoConfig, run_demo

    changes = {k: v for k, v in options.items() if v is not None}
    changes.update(out=out, data=data_dir)
    if scenes:
        changes["scenes"] = list(scenes)
    config = DemoConfig.quick(**changes) if quick else DemoConfig(**changes)
    run_demo(config, echo=click.echo)


if __name__ == "__main__":
    console()
