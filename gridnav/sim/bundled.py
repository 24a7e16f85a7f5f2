"""The bundled scenes rendered at their defaults: ``gridnav data``, cached.

A file is rendered again only when its scene file or the rendering options changed: the
file's provenance records both (the scene's SHA-256 and every option). Imported when the
command line is built (``gridnav demo``'s help shows :data:`PAPER_SCENES`), so the renderer
and the validator are imported inside the functions that use them.
"""

import json
from pathlib import Path

from gridnav.errors import GridnavError
from gridnav.outputs import file_sha256


def _bundled_folder() -> Path:
    """The folder of the bundled scenes: the package data ``gridnav.scenes`` of an installed
    wheel, or ``scenes/`` of a source checkout (which an editable install maps to it)."""
    from importlib.resources import files

    try:
        return Path(files("gridnav.scenes"))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[1] / "scenes"


#: The scenes bundled with gridnav (installed as package data).
SCENES = _bundled_folder()
#: The paper's four simulated rooms (its Table 1).
PAPER_SCENES = ("kitchen", "living_room", "bathroom", "tiny_bathroom")


def render_bundled(out, names=PAPER_SCENES, *, size: int = 64, samples: int = 5, workers: int = 2, seed: int = 0,
                   echo=print) -> list[Path]:
    """Render the named bundled scenes into ``out/NAME.h5`` unless an up-to-date file is there.
    A name that is an MJCF file's path (``*.xml``: an imported scene folder's, say) is rendered
    the same way, into ``out/STEM.h5``."""
    from gridnav.sim.render_scene import RenderConfig  # numpy, h5py: not at `gridnav --help` (see the top)

    scenes = []
    for name in names:  # every name checked before anything renders
        scene = Path(name) if str(name).endswith(".xml") else SCENES / f"{name}.xml"
        if str(name).endswith(".xml") and not scene.is_file():
            raise GridnavError(f"{scene}: no such scene file")
        if not scene.is_file():
            known = ", ".join(sorted(p.stem for p in SCENES.glob("*.xml"))) or "none (not a source checkout?)"
            raise GridnavError(f"{scene}: no bundled scene {scene.stem!r} (bundled: {known})")
        scenes.append(scene)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for scene in scenes:
        path = out / f"{scene.stem}.h5"
        paths.append(rendered(RenderConfig(scene=str(scene), output=str(path), width=size, height=size,
                                           samples=samples, workers=workers, seed=seed), echo=echo))
    return paths


def rendered(config, *, progress: bool | None = None, echo=print) -> Path:
    """``config.output`` rendered from ``config`` (a :class:`gridnav.sim.render_scene.RenderConfig`):
    the file already there when it was made from the same scene bytes (SHA-256) with every
    option the same and validates, else rendered again. The one render cache of gridnav:
    ``gridnav data``, ``gridnav demo``, ``experiment noise`` and the benchmarks use it."""
    from gridnav.data.validate import validate  # numpy, h5py: not at `gridnav --help` (see the top)
    from gridnav.sim.render_scene import render_scene

    path = Path(config.output)
    if path.exists() and not path.is_file():
        raise GridnavError(f"{path}: is not a file, so the rendering of {config.scene} cannot go there; "
                           f"move it away or choose another output")
    if _up_to_date(path, config, file_sha256(config.scene)):
        problems = validate(path)
        if not problems:
            echo(f"{path}: up to date")
            return path
        echo(f"{path}: does not validate ({problems[0]}); rendering it again")
    elif path.is_file():
        echo(f"{path}: made from another scene or other options; rendering it again")
    render_scene(config, progress=progress, echo=echo)
    return path


def _up_to_date(path: Path, config, scene_sha256: str) -> bool:
    from dataclasses import asdict

    import h5py

    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            provenance = json.loads(f.attrs["provenance"])
    except (OSError, RuntimeError, KeyError, ValueError, TypeError):
        return False
    wanted = asdict(config)
    for key in ("output", "shard", "workers", "max_states"):  # how it was made, not what it holds
        wanted.pop(key)
    recorded = provenance.get("options")
    if not isinstance(recorded, dict):
        return False
    # the scene by name (recorded with or without its folder, gridnav --full-paths); its SHA-256 says which
    recorded = dict(recorded, scene=Path(str(recorded.get("scene"))).name)
    wanted["scene"] = Path(wanted["scene"]).name
    return provenance.get("scene_sha256") == scene_sha256 and recorded == wanted
