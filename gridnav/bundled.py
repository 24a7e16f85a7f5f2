"""The bundled scenes rendered at their defaults: ``gridnav data``, cached.

A file is rendered again only when its scene file or the rendering options changed: the
file's provenance records both (the scene's SHA-256 and every option).
"""

import json
from pathlib import Path

import h5py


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
    """Render the named bundled scenes into ``out/NAME.h5`` unless an up-to-date file is there."""
    from .dataset import file_sha256
    from .errors import GridnavError
    from .render_scene import RenderConfig, render_scene
    from .validate import validate

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in names:
        scene = SCENES / f"{name}.xml"
        if not scene.is_file():
            known = ", ".join(sorted(p.stem for p in SCENES.glob("*.xml"))) or "none (not a source checkout?)"
            raise GridnavError(f"{scene}: no bundled scene {name!r} (bundled: {known})")
        path = out / f"{name}.h5"
        config = RenderConfig(scene=str(scene), output=str(path), width=size, height=size, samples=samples,
                              workers=workers, seed=seed)
        if path.exists() and not path.is_file():
            raise GridnavError(f"{path}: is not a file, so the rendering of {name!r} cannot go there; "
                               f"move it away or pass another -o")
        if _up_to_date(path, config, file_sha256(scene)):
            problems = validate(path)
            if not problems:
                echo(f"{path}: up to date")
                paths.append(path)
                continue
            echo(f"{path}: does not validate ({problems[0]}); rendering it again")
        render_scene(config, echo=echo)
        paths.append(path)
    return paths


def _up_to_date(path: Path, config, scene_sha256: str) -> bool:
    from dataclasses import asdict

    if not path.is_file():
        return False
    try:
        with h5py.File(path, "r") as f:
            provenance = json.loads(f.attrs["provenance"])
    except (OSError, RuntimeError, KeyError, ValueError, TypeError):
        return False
    wanted = asdict(config)
    for key in ("output", "shard", "workers", "max_states"):
        wanted.pop(key)
    return provenance.get("scene_sha256") == scene_sha256 and provenance.get("options") == wanted
