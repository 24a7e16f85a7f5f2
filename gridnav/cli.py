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
from typing import ClassVar

import click

from gridnav import __version__, robot
from gridnav.errors import GridnavError
from gridnav.real.config import OCCUPANCY_RESOLUTION_M, ImportConfig
from gridnav.sim.config import RenderConfig, default
from gridnav.sim.render import GL_CHOICES


def _debug(ctx) -> bool:
    return bool(ctx.find_root().params.get("debug")) or _debug_env()


class GridnavGroup(click.Group):
    """A click group that is gridnav's one error boundary (see the module docstring), and
    finds the trainer's commands in :mod:`merlin.cli` only when one is called or listed (so
    the data toolkit never imports the trainer)."""

    #: command name -> "module:attribute" of the commands that live in the trainer's package
    LAZY: ClassVar[dict] = {"train": "merlin.cli:train", "evaluate": "merlin.cli:evaluate",
                            "experiment": "merlin.cli:experiment", "plot-policy": "merlin.cli:plot_policy",
                            "demo": "merlin.cli:demo", "drive": "merlin.cli:drive"}

    def list_commands(self, ctx):
        return sorted([*super().list_commands(ctx), *self.LAZY])

    def get_command(self, ctx, name):
        if name in self.LAZY:
            import importlib

            module, attribute = self.LAZY[name].split(":")
            return getattr(importlib.import_module(module), attribute)
        return super().get_command(ctx, name)

    def invoke(self, ctx):
        from gridnav.outputs import handle_signals, hold_until_exit

        with handle_signals():
            try:
                return self._invoke(ctx)
            except BaseException as error:
                hold_until_exit(error)
                raise

    def _invoke(self, ctx):
        from gridnav.outputs import Interrupted, interrupted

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
            from gridnav.errors import describe

            message = describe(error)
            if message.startswith("unexpected"):
                message += " (run with --debug for the traceback)"
            raise click.ClickException(message) from None


def _invocation() -> dict:
    """The command and its resolved options, for a file's provenance."""
    from gridnav.outputs import provenance_path

    ctx = click.get_current_context()
    return {"command": ctx.command_path,
            "options": {k: provenance_path(v) if isinstance(v, Path) else str(v) for k, v in ctx.params.items()},
            "gridnav": __version__}


def output_path(ctx, param, value):
    """An output path: its folder must exist, and it must not be a folder itself."""
    if value is None:
        return value
    path = Path(value)
    if path.is_dir():
        raise click.BadParameter(f"{path} is a folder; give a file name such as {path / 'out.h5'}")
    if not path.parent.is_dir():
        raise click.BadParameter(f"the folder {path.parent} does not exist; create it first")
    return path


def output_in_new_folder(ctx, param, value):
    """An output path whose folder is made when the output is written (and left unmade when the
    command refuses): it must not be a folder itself, nor lie below a file."""
    if value is None:
        return value
    from gridnav.outputs import check_output_folder

    path = Path(value)
    if path.is_dir():
        raise click.BadParameter(f"{path} is a folder; give a file name such as {path / 'README.md'}")
    try:
        check_output_folder(path.parent)
    except GridnavError as error:
        raise click.BadParameter(str(error)) from None
    return path


def _rendering(name: str):
    """A render-scene default, from :class:`gridnav.sim.config.RenderConfig`."""
    return default(RenderConfig, name)


def _importing(name: str):
    """An import-real default, from :class:`gridnav.real.config.ImportConfig`."""
    return default(ImportConfig, name)


class FiniteRange(click.FloatRange):
    """A float option in a range that also refuses NaN and infinities (which pass range checks)."""

    def convert(self, value, param, ctx):
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


existing_file = click.Path(exists=True, dir_okay=False, path_type=Path)


class GridSource(click.ParamType):
    """A grid file: a local path (that exists, unless ``must_exist`` is False) or an http(s)
    URL, read lazily with range requests (gridnav.data.remote)."""

    name = "FILE|URL"

    def __init__(self, must_exist: bool = True):
        self.must_exist = must_exist

    def convert(self, value, param, ctx):
        from gridnav.data.transport import is_url, url_problem

        if isinstance(value, str) and is_url(value):
            problem = url_problem(value)
            if problem:
                self.fail(f"{value}: {problem}", param, ctx)
            return value
        if not self.must_exist:
            return Path(value)
        return existing_file.convert(value, param, ctx)


#: A grid file or URL that must exist.
GRID_SOURCE = GridSource()


class DataTail(click.Argument):
    """The files after the first of ``--data A.h5 B.h5 ...``: click gives an option one value,
    so the rest arrive as arguments. Left out of the usage line, where ``--data`` names them."""

    def get_usage_pieces(self, ctx):
        return []


def data_tail(type_=None):
    """The :class:`DataTail` argument ``more_data`` of a command that takes ``--data``."""
    return click.argument("more_data", nargs=-1, type=type_ or GRID_SOURCE, cls=DataTail)


def hidden_alias(old: str, parameter: str, **option):
    """Keep ``old`` (a former spelling of the option ``parameter``) working, out of ``--help``:
    the command receives its value as ``parameter`` when the new spelling is not given, and a
    usage error when both are, with different values."""
    import functools

    def decorate(command):
        @functools.wraps(command)
        def wrapper(*args, **kwargs):
            value = kwargs.pop(f"{parameter}__alias")
            if value is not None:
                if kwargs.get(parameter) not in (None, value):
                    raise click.UsageError(f"{old} is the old spelling of --{parameter.replace('_', '-')}; give one "
                                           f"of them")
                kwargs[parameter] = value
            return command(*args, **kwargs)

        return click.option(old, f"{parameter}__alias", hidden=True, **option)(wrapper)

    return decorate
#: Seeds: what numpy, torch and the file format all take.
SEED = click.IntRange(0, 2**31 - 1)
#: The options of the dataset card (gridnav.data.annotate), as (option, parameter, help).
CARD_OPTIONS = (
    ("--title", "title", "Dataset card: the dataset's title."),
    ("--description", "description", "Dataset card: what the data is, a sentence or a paragraph."),
    ("--license", "license", "Dataset card: an SPDX licence expression such as CC-BY-4.0 or MIT."),
    ("--citation", "citation", "Dataset card: a BibTeX file (.bib) with the reference to cite."),
    ("--author", "authors", "Dataset card: an author; repeat for several."),
    ("--url", "url", "Dataset card: where the dataset is published (http:// or https://)."),
)


def card_options(command):
    """Add the dataset card's options; the command receives them as one ``card``
    (:class:`gridnav.data.annotate.Card`), checked before any work (a bad value exits 2)."""
    import functools

    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        kwargs["card"] = card_from_options({name: kwargs.pop(name) for _, name, _ in CARD_OPTIONS})
        return command(*args, **kwargs)

    for option, name, text in reversed(CARD_OPTIONS):
        if name == "citation":
            wrapper = click.option(option, name, type=existing_file, help=text)(wrapper)
        else:
            wrapper = click.option(option, name, multiple=name == "authors", help=text)(wrapper)
    return wrapper


def card_from_options(values: dict):
    """The :class:`gridnav.data.annotate.Card` of the card options given (a citation read from its file)."""
    from gridnav.data.card import Card

    values = dict(values)
    citation = values.get("citation")
    if citation is not None:
        try:
            values["citation"] = Path(citation).read_text(encoding="utf-8")
        except UnicodeDecodeError as error:
            raise click.BadParameter(f"{citation}: not UTF-8 text (byte {error.start}); save it as UTF-8",
                                     param_hint="--citation") from None
    values["authors"] = tuple(values.get("authors") or ())
    card = Card(**values)
    problems = card.problems()
    if problems:
        option = next((o for o, name, _ in CARD_OPTIONS if problems[0].startswith(name)), "--license")
        raise click.BadParameter(problems[0] + (f" (in {citation})" if option == "--citation" else ""),
                                 param_hint=option)
    return card


@click.group(cls=GridnavGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="gridnav")
@click.option("--debug", is_flag=True, help="Show the traceback of an unexpected error (also GRIDNAV_DEBUG=1).")
@click.option("--full-paths", is_flag=True,
              help="Record the full paths of inputs and outputs in a written file's provenance, not only their "
                   "names (also GRIDNAV_FULL_PATHS=1).")
def main(debug, full_paths):
    """Offline grid environments for multi-environment visual navigation (MERLIN).

    Grid files follow the HDF5 schema v1 documented in data/README.md.
    """
    if full_paths:
        from gridnav.outputs import FULL_PATHS_ENV

        os.environ[FULL_PATHS_ENV] = "1"  # the rendering and import workers inherit it


def console():
    """The ``gridnav`` script: :func:`main`, then an exit that skips HDF5's own clean-up when a
    failed write (a full disk) left the library with a file it cannot close, which would
    otherwise crash the interpreter on the way out."""
    from gridnav import outputs

    outputs._hdf5["console"] = True
    # Python's resource tracker (a process of its own, started with these warning options)
    # unlinks the semaphores of a process killed by SIGKILL, and warns that it found them
    # "leaked" as it does: after a kill -9 that line would be the only output, and a false one
    sys.warnoptions.append("ignore:resource_tracker:UserWarning")
    if not _debug_env():
        sys.unraisablehook = outputs.quiet_unraisable
        sys.excepthook = outputs.quiet_excepthook
    code = 0
    try:
        main()
    except SystemExit as exit:
        code = exit.code if isinstance(exit.code, int) else (0 if exit.code is None else 1)
    if outputs.hdf5_unclosed(failed=code != 0):
        outputs.release_multiprocessing()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


def _debug_env() -> bool:
    return os.environ.get("GRIDNAV_DEBUG", "") not in ("", "0") or "--debug" in sys.argv[1:2]


@main.command()
@click.argument("file", type=GRID_SOURCE)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(file, as_json):
    """Summarise a grid file: environment, states, views, grid step, noise, size."""
    from gridnav.data.summary import card_rows, rows, summary

    facts = summary(file)
    if as_json:
        click.echo(json.dumps(facts, indent=2))
        return
    click.echo(str(file))
    for name, value in rows(facts) + card_rows(facts):
        click.echo(f"  {name:<13} {value}")


@main.command()
@click.argument("files", nargs=-1, required=True, type=GridSource(must_exist=False))
@click.option("--verify", is_flag=True,
              help="Also recompute every dataset's SHA-256 and compare it with the one recorded at writing.")
def validate(files, verify):
    """Check grid files against schema v1; exit 1 if any problem is found."""
    from gridnav.data.checksums import verify as verify_bytes
    from gridnav.data.validate import validate as check
    from gridnav.errors import describe

    failed = 0
    for path in files:
        unverified = checked = None
        try:
            problems = check(path)
            if verify and not problems:
                problems, unverified = verify_bytes(path)
                checked = True
        except Exception as error:  # anything else: reported for this file, and the next files still checked
            problem = describe(error)
            problems = [problem.removeprefix(f"{path}: ")]  # the line names the file once
        if problems:
            failed += 1
            for problem in problems:
                click.echo(f"{path}: {problem}")
        elif checked and unverified:
            click.echo(f"{path}: valid, but {len(unverified)} datasets have no checksum, so their bytes cannot be "
                       f"verified ({', '.join(unverified[:4])}{' ...' if len(unverified) > 4 else ''}): the file "
                       f"was written before gridnav recorded checksums, or by another tool")
        elif checked:
            click.echo(f"{path}: valid, every dataset's bytes as written")
        else:
            click.echo(f"{path}: valid")
    if failed:
        click.echo(f"{failed} of {len(files)} files have problems", err=True)
        sys.exit(1)


@main.command()
@click.argument("file", type=existing_file)
@card_options
@click.option("--clear", multiple=True, type=click.Choice(["title", "description", "license", "citation", "authors",
                                                            "url"]),
              help="Remove a field of the card; repeat for several.")
def annotate(file, card, clear):
    """Set or change the dataset card of a grid file (licence, citation, ...), data untouched."""
    from gridnav.data.annotate import annotate as change
    from gridnav.data.summary import card_rows

    if not card.attrs() and not clear:
        raise click.UsageError("nothing to change: give card options (--license, --citation, ...) or --clear FIELD")
    after = change(file, card, clear=clear)
    click.echo(f"{file}: card updated")
    for name, value in card_rows({"card": after.as_dict()}):
        click.echo(f"  {name:<13} {value}")


@main.command("card")
@click.argument("file", type=GRID_SOURCE)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_in_new_folder,
              help="The Markdown card to write, e.g. DATASET/README.md (its folder is made if need be); its preview "
                   "image goes beside it as NAME-preview.png.")
def card_command(file, output):
    """Write a Markdown dataset card: contents, provenance, preview, licence, citation, loading."""
    from gridnav.data.annotate import write_card

    image = write_card(file, output)
    click.echo(f"wrote {output} and {image}")


@main.command()
@click.argument("file", type=GRID_SOURCE)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path,
              help="The PNG to write.")
@click.option("--cell-px", type=click.IntRange(4, 200),
              help="Size of a grid cell on the map, in pixels (default: fit the map in about 420 pixels).")
@click.option("--states", "rows", default=6, show_default=True, type=click.IntRange(1, 64),
              help="How many states the contact sheet shows.")
@click.option("--views", "columns", default=4, show_default=True, type=click.IntRange(1, 64),
              help="How many views of each state it shows.")
@click.option("--overlay", type=click.Choice(["none", "class", "instance"]), default="none", show_default=True,
              help="Tint the views by their class or instance ids (a file rendered with --segmentation).")
def preview(file, output, cell_px, rows, columns, overlay):
    """Draw a top-down map of the states and moves beside a contact sheet of views."""
    from gridnav.data.preview import write_preview

    height, width, _ = write_preview(file, output, cell_px=cell_px, rows=rows, columns=columns, overlay=overlay)
    click.echo(f"wrote {output} ({width}x{height})")


@main.command(short_help="Look at grid files in the browser: map, views, paths, card (local files or URLs).")
@click.argument("files", nargs=-1, required=True, type=GRID_SOURCE)
@click.option("--port", type=click.IntRange(0, 65535), default=8765, show_default=True,
              help="Port to serve on (0: any free port).")
@click.option("--host", default="127.0.0.1", show_default=True,
              help="Address to serve on. The default is the loopback interface: only this machine can open the "
                   "page; 0.0.0.0 shares it with your network (anyone who can reach the port sees the files).")
@click.option("--open", "open_browser", is_flag=True, help="Open the page in the default browser.")
@click.option("--run", "run", type=click.Path(exists=True, file_okay=False, path_type=Path),
              help="A trained run folder: the page can draw its policy's moves toward a target (needs torch).")
def view(files, port, host, open_browser, run):
    """Serve a page that shows grid files: the top-down map (pan, zoom), each state's views
    with depth and segmentation where stored, the shortest path to a target, the dataset card
    and validate's verdict. Views are read per click, never the whole file; over http(s) with
    range requests."""
    from gridnav.view import Viewer, make_server

    if run is not None:
        try:
            import torch  # noqa: F401
        except ImportError:
            raise click.UsageError("--run needs torch: pip install 'gridnav[train]'") from None
    viewer = Viewer(files, run=run)
    try:
        server = make_server(viewer, host, port)
        url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{server.server_address[1]}/"
        names = ", ".join(f"{d.name} ({d.grid.num_states} states)" for d in viewer.datasets)
        scope = ("loopback only: only this machine can open it (--host 0.0.0.0 shares it)"
                 if host in ("127.0.0.1", "localhost", "::1") else f"on {host}: anyone who can reach the port can")
        click.echo(f"gridnav view: {names} at {url} ({scope}); Ctrl-C stops")
        for d in viewer.datasets:
            read, size = d.grid.transferred_bytes, d.grid.size_bytes
            if read is not None:
                click.echo(f"  {d.grid.path}: opened after reading {read / 1024:.0f} KiB of {size / 2**20:.1f} MiB "
                           f"({100 * read / size:.1f}%)")
        if open_browser:
            import webbrowser

            webbrowser.open(url)
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            click.echo("gridnav view: stopped")
        finally:
            server.server_close()
    finally:
        viewer.close()


@main.command()
@click.argument("file", type=GRID_SOURCE)
@click.option("--format", "fmt", type=click.Choice(["zhu2017"]), required=True,
              help="zhu2017: the scene dumps of Zhu et al. 2017 (see data/README.md).")
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path)
def export(file, fmt, output):
    """Write a grid file in another format."""
    from gridnav.data.formats.zhu2017 import export_zhu

    export_zhu(file, output)
    click.echo(f"wrote {output} ({fmt})")


@main.command("import-zhu", short_help="Read a Zhu et al. 2017 scene dump into a grid file.")
@click.argument("file", type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path)
@click.option("--env-name", help="Environment name (default: the file's stem).")
@click.option("--grid-step", type=FiniteRange(min=0, min_open=True),
              help="Grid step in metres (default: the smallest spacing of the locations).")
@click.option("--source", "source_kind", type=click.Choice(["sim", "real"]), default="sim", show_default=True)
@click.option("--fovy", type=FiniteRange(1, 179), help="Vertical field of view in degrees [default: unknown].")
@click.option("--camera-height", type=FiniteRange(min=0, min_open=True),
              help="Camera height in metres [default: unknown].")
@card_options
def import_zhu(file, output, env_name, grid_step, source_kind, fovy, camera_height, card):
    """Read a Zhu et al. 2017 scene dump into a schema v1 grid file."""
    from gridnav.data.formats.zhu2017 import import_zhu as convert

    fovy = float("nan") if fovy is None else fovy  # NaN: unknown, as the schema says
    camera_height = float("nan") if camera_height is None else camera_height
    result = convert(file, output, env_name=env_name, grid_step=grid_step, source_kind=source_kind,
                     fovy_deg=fovy, camera_height_m=camera_height, invocation=_invocation(), card=card)
    note = ""
    if result["distance_mismatches"]:
        note = (f"; warning: the dump's shortest_path_distance differs from a breadth-first search of its graph "
                f"in {result['distance_mismatches']} entries, the search's values were written")
    click.echo(f"wrote {output}: {result['states']} states, grid step {result['grid_step_m']:g} m{note}")


@main.command("import-kulhanek", short_help="Read a compiled dataset of Kulhánek et al. 2021 into a grid file.")
@click.argument("file", type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path)
@click.option("--size", "image_group", help="Image size group HxW, e.g. 84x84 [default: the file's only one].")
@click.option("--images", type=click.Choice(["images", "augmented_images"]), default="images", show_default=True,
              help="The photos, or their augmented renderings.")
@click.option("--renders", default=1, show_default=True, type=click.IntRange(1, 1000),
              help="With augmented_images: renderings of each photo to keep (K = photos x renders).")
@click.option("--depth", is_flag=True, help="Also store their depth images, in metres.")
@click.option("--depth-scale", default=0.001, show_default=True, type=FiniteRange(min=0, min_open=True),
              help="Metres per unit of their uint16 depth (0.001: millimetres).")
@click.option("--grid-step", type=FiniteRange(min=0, min_open=True),
              help="Grid step in metres [default: measured from the images' positions].")
@click.option("--env-name", help="Environment name [default: the file's stem without _compiled].")
@click.option("--fovy", type=FiniteRange(1, 179), help="Vertical field of view in degrees [default: unknown].")
@click.option("--camera-height", type=FiniteRange(min=0, min_open=True),
              help="Camera height in metres [default: unknown].")
@card_options
def import_kulhanek(file, output, image_group, images, renders, depth, depth_scale, grid_step, env_name, fovy,
                    camera_height, card):
    """Read a compiled grid dataset of Kulhánek et al. 2021 (real TurtleBot photos) into a grid file."""
    from gridnav.data.formats.kulhanek import import_kulhanek as convert

    result = convert(file, output, size=image_group, images=images, renders=renders, depth=depth,
                     depth_scale=depth_scale, grid_step=grid_step, env_name=env_name,
                     fovy_deg=float("nan") if fovy is None else fovy,
                     camera_height_m=float("nan") if camera_height is None else camera_height,
                     invocation=_invocation(), card=card)
    dropped = (f"; {result['dropped_cells']} cells lacked a heading and were left out" if result["dropped_cells"]
               else "")
    click.echo(f"wrote {output}: {result['states']} states, {result['views']} views per state, "
               f"{result['images']} photos, grid step {result['grid_step_m']:g} m{dropped}")


@main.command("import-mesh", short_help="Make a MuJoCo scene folder of an interior's meshes (glTF, OBJ, PLY, Habitat).")
@click.argument("file", type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path, file_okay=False),
              help="The scene folder to make (new, or empty): NAME.xml, meshes/, textures/, import.json.")
@click.option("--name", help="The scene's name and its MJCF's [default: the input's name].")
@click.option("--up", type=click.Choice(["auto", "y", "z"]), default="auto", show_default=True,
              help="The mesh's up axis (auto: the smallest extent of a room-like mesh, else y for glTF and OBJ, "
                   "z for PLY); a scene file's assets say their own.")
@click.option("--scale", default=1.0, show_default=True, type=FiniteRange(min=0, min_open=True),
              help="Metres per unit of the mesh.")
@click.option("--class", "label", help="The semantic class of a single mesh.")
@click.option("--classes", type=existing_file,
              help='A class mapping (TOML): [classes] of "NODE-PATTERN" = "CLASS" lines, matched against node '
                   'and instance names; it wins over a scene file\'s classes.')
@click.option("--grid-step", default=robot.DEFAULT_GRID_STEP_M, show_default=True,
              type=FiniteRange(min=0, min_open=True),
              help="The scene's default grid step in metres (gridnav_grid_step).")
@click.option("--resolution", default=0.05, show_default=True, type=FiniteRange(0.005, 1.0),
              help="Metres per cell of the collision raster made from the triangles.")
@click.option("--texture-size", default=1024, show_default=True, type=click.IntRange(16, 8192),
              help="Longest side of a stored texture (larger ones are resized).")
@click.option("--max-triangles", default=2_000_000, show_default=True, type=click.IntRange(1),
              help="Refuse a mesh declaring more triangles (checked before it is decoded).")
def import_mesh(file, output, name, up, scale, label, classes, grid_step, resolution, texture_size, max_triangles):
    """Make a self-contained MuJoCo scene folder from a mesh (.glb, .gltf, .obj with its .mtl, .ply), a
    Habitat .scene_instance.json or a gridnav scene .toml: visual meshes and PNG textures, collision
    boxes from the triangles (not the meshes' hulls), the floor at z = 0. render-scene, preview,
    drive and data take the folder's NAME.xml like a bundled scene."""
    from gridnav.sim.import_mesh import ImportMeshConfig
    from gridnav.sim.import_mesh import import_mesh as run

    run(ImportMeshConfig(input=str(file), output=str(output), name=name, up=up, scale=scale, label=label,
                         classes=str(classes) if classes else None,
                         grid_step=grid_step, resolution=resolution, texture_size=texture_size,
                         max_triangles=max_triangles), echo=click.echo)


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
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path,
              help="The grid file to write (a part file with --shard).")
@click.option("--grid-step", type=FiniteRange(min=0, min_open=True),
              help=f"Grid step α in metres [default: the scene's gridnav_grid_step, else "
                   f"{robot.DEFAULT_GRID_STEP_M:g}].")
@click.option("--size", default=f"{_rendering('width')}x{_rendering('height')}", show_default=True,
              callback=_size, help="Image size WIDTHxHEIGHT.")
@click.option("--samples", default=_rendering("samples"), show_default=True, type=click.IntRange(1, 1000),
              help="Views per state K: view 0 nominal, the others noisy.")
@click.option("--noise", type=click.Choice(["none", "gaussian", "uniform"]), default=_rendering("noise"),
              show_default=True,
              help="gaussian: offsets from N(0, (αρ)²); uniform: from U(-αρ, αρ).")
@click.option("--noise-ratio", default=_rendering("noise_ratio"), show_default=True, type=FiniteRange(min=0),
              help="ρ.")
@click.option("--yaw-noise", default=_rendering("yaw_noise"), show_default=True, type=FiniteRange(min=0),
              help="Yaw noise in degrees (standard deviation or half-width).")
@click.option("--camera-height", type=FiniteRange(min=0, min_open=True),
              help=f"Camera height in metres [default: the scene's gridnav_camera_height, else "
                   f"{robot.DEFAULT_CAMERA_HEIGHT_M:g}].")
@click.option("--fovy", default=_rendering("fovy"), show_default=True, type=FiniteRange(1, 179),
              help="Vertical field of view in degrees.")
@click.option("--robot-radius", default=_rendering("robot_radius"), show_default=True,
              type=FiniteRange(min=0, min_open=True),
              help="Robot radius in metres (free space and clear moves).")
@click.option("--robot-height", default=_rendering("robot_height"), show_default=True, type=FiniteRange(min=0.05),
              help="Robot height in metres: obstacles above it do not block.")
@click.option("--seed", default=_rendering("seed"), show_default=True, type=SEED)
@click.option("--gl", type=click.Choice(GL_CHOICES), default=_rendering("gl"), show_default=True,
              help="Headless GL backend; auto tries EGL, then OSMesa (MUJOCO_GL, when set, wins).")
@click.option("--shadows/--no-shadows", default=_rendering("shadows"), show_default=True,
              help="Shadows, with a 256 shadow map (MuJoCo's default 4096 is far slower on software GL).")
@click.option("--depth", is_flag=True, help="Also store depth images (metres; inf where nothing is hit).")
@click.option("--segmentation", is_flag=True,
              help="Also store each view's instance and class ids, with their label table (schema 1.2).")
@click.option("--randomize", metavar="KINDS",
              help="Randomise each view's appearance: some of lights,materials,textures (comma-separated), "
                   "seeded by --seed and recorded per view.")
@click.option("--randomize-pool", type=click.Choice(["train", "test"]), default=_rendering("randomize_pool"),
              show_default=True, help="The texture pool of --randomize textures: two disjoint sets.")
@click.option("--workers", default=_rendering("workers"), show_default=True, type=click.IntRange(1, 256),
              help="Rendering processes.")
@click.option("--shard", callback=_shard, help="Render only part I of N (1-based) into a part file for `merge`.")
@click.option("--floor-geom", help="Name of the floor geom [default: the one plane, or the geom named 'floor'].")
@click.option("--env-name", help="Environment name [default: the scene file's stem].")
@click.option("--max-states", default=_rendering("max_states"), show_default=True, type=click.IntRange(1),
              help="Refuse, before planning, a floor whose grid could hold more states (4 per cell).")
@click.option("--progress/--no-progress", default=None, help="Progress bar [default: on a terminal].")
@card_options
def render_scene(scene, output, size, progress, card, **options):
    """Render a MuJoCo scene into a grid environment file of noisy grid viewpoints."""
    from gridnav.sim.render_scene import RenderConfig
    from gridnav.sim.render_scene import render_scene as run

    config = RenderConfig(scene=str(scene), output=str(output), width=size[0], height=size[1], **options)
    run(config, progress=progress, echo=click.echo, card=card)


@main.command()
@click.argument("parts", nargs=-1, required=True, type=existing_file)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path)
@card_options
def merge(parts, output, card):
    """Merge the part files of `render-scene --shard` into one grid file."""
    from gridnav.data.parts import merge_parts

    merge_parts(parts, output, echo=click.echo, card=card)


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
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), callback=output_path,
              help="The grid file to write; the coverage report goes beside it as NAME.coverage.json.")
@click.option("--grid-step", required=True, type=FiniteRange(min=0, min_open=True),
              help="Grid step α in metres at which the photos were taken.")
@click.option("--pattern", help='Filename template such as "{x}_{y}_{yaw}.jpg" (also {k}, a shot index).')
@click.option("--poses", type=existing_file, help="Pose manifest CSV with columns image, x, y, yaw (m, deg).")
@click.option("--units", type=click.Choice(["cells", "m"]), default=_importing("units"), show_default=True,
              help="Pattern x, y: grid indices or metres.")
@click.option("--yaw-units", type=click.Choice(["deg", "index"]), default=_importing("yaw_units"),
              show_default=True,
              help="Pattern yaw: degrees or a rotation index 0..3.")
@click.option("--origin", default="0 0", show_default=True, callback=_pair,
              help="World x, y in metres of cell (0, 0).")
@click.option("--pos-tolerance", type=FiniteRange(min=0), help="Metres from the cell centre [default: α/4].")
@click.option("--yaw-tolerance", default=_importing("yaw_tolerance"), show_default=True, type=FiniteRange(0, 45),
              help="Degrees from the rotation.")
@click.option("--calibration", type=existing_file, help="ROS camera_info YAML: undistort the photos.")
@click.option("--size", default=f"{_importing('width')}x{_importing('height')}", show_default=True,
              callback=_size, help="Stored image size WIDTHxHEIGHT (centre crop to its aspect, then resize).")
@click.option("--blocked", type=existing_file, help="Blocked moves, one 'i0 j0 i1 j1' per line.")
@click.option("--occupancy", type=existing_file, help="Occupancy map: a ROS map_server YAML, or an image.")
@click.option("--occupancy-resolution", type=FiniteRange(*OCCUPANCY_RESOLUTION_M),
              help="Metres per pixel of an occupancy image.")
@click.option("--occupancy-origin", callback=_pair, help="World x, y of an occupancy image's bottom-left corner.")
@click.option("--require-all-rotations", is_flag=True, help="Fail when a photographed cell lacks a rotation.")
@click.option("--strict", is_flag=True, help="Fail when any file is rejected.")
@click.option("--env-name", help="Environment name [default: the folder's name].")
@click.option("--workers", default=_importing("workers"), show_default=True, type=click.IntRange(1, 64),
              help="Decoding threads.")
@click.option("--max-photo-megapixels", default=_importing("max_photo_megapixels"), show_default=True,
              type=FiniteRange(min=0, min_open=True),
              help="Reject photos whose header declares more pixels, before decoding them.")
@click.option("--max-cells", default=_importing("max_cells"), show_default=True, type=click.IntRange(1),
              help="Refuse photographed cells spread over a larger grid (a pose typo would ask for gigabytes).")
@card_options
def import_real(folder, output, size, poses, calibration, blocked, occupancy, card, **options):
    """Import a folder of robot photos taken at grid positions into a grid file."""
    from gridnav.real.importer import ImportConfig
    from gridnav.real.importer import import_real as run

    config = ImportConfig(folder=str(folder), output=str(output), width=size[0], height=size[1],
                          poses=poses and str(poses), calibration=calibration and str(calibration),
                          blocked=blocked and str(blocked), occupancy=occupancy and str(occupancy), **options)
    run(config, echo=click.echo, card=card)


@main.command()
@click.option("-o", "--out", type=click.Path(file_okay=False, path_type=Path), default=Path("data"),
              show_default=True, help="Folder for the rendered files.")
@click.option("--scenes", multiple=True,
              help="Bundled scene names, or MJCF files (an imported scene's NAME.xml): repeat the option or "
                   "separate them with commas [default: the paper's four rooms].")
@click.option("--size", type=click.IntRange(8, 1024), default=64, show_default=True, help="View size in pixels.")
@click.option("--samples", type=click.IntRange(1, 1000), default=5, show_default=True, help="Views per state.")
@click.option("--workers", type=click.IntRange(1, 64), default=2, show_default=True, help="Rendering processes.")
@click.option("--seed", type=SEED, default=0, show_default=True)
def data(out, scenes, size, samples, workers, seed):
    """Render the bundled scenes at their defaults (skipped when up to date)."""
    from gridnav.sim.bundled import PAPER_SCENES, render_bundled

    # --scenes a,b as --scenes a --scenes b (a file whose own name has a comma stays whole)
    names = [part for value in scenes for part in ([value] if Path(value).exists() else value.split(",")) if part]
    render_bundled(out, names or PAPER_SCENES, size=size, samples=samples, workers=workers, seed=seed,
                   echo=click.echo)


if __name__ == "__main__":
    console()
