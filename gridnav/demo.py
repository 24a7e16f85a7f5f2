"""``gridnav demo``: the main job on bundled defaults, end to end on this machine.

It renders a bundled MuJoCo scene (``scenes/kitchen.xml`` by default) into a grid file at
the scene's default grid step (free space from the scene's collision geometry, noisy views
rendered headlessly, the file written atomically), validates the file, and draws its
preview. Later issues extend this job to render → train → evaluate.
"""

from dataclasses import dataclass
from pathlib import Path

from .errors import GridnavError

#: The scenes bundled with a source checkout of gridnav.
SCENES = Path(__file__).resolve().parents[1] / "scenes"


@dataclass
class DemoConfig:
    """Options of ``gridnav demo`` (one source of defaults)."""

    out: Path = Path("runs/demo")
    scene: Path = SCENES / "kitchen.xml"
    size: int = 64
    samples: int = 3
    workers: int = 1
    seed: int = 0


def run_demo(config: DemoConfig, echo=print) -> dict:
    """Render, validate and preview the demo grid; returns the file's summary."""
    from .preview import write_preview
    from .render_scene import RenderConfig, render_scene
    from .summary import summary
    from .validate import validate

    scene = Path(config.scene)
    if not scene.is_file():
        raise GridnavError(f"{scene}: the bundled scene is missing; run gridnav demo from a source checkout "
                           f"of gridnav (pip install -e .) or pass --scene")
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{scene.stem}.h5"
    render_scene(RenderConfig(scene=str(scene), output=str(path), width=config.size, height=config.size,
                              samples=config.samples, workers=config.workers, seed=config.seed), echo=echo)
    problems = validate(path)
    if problems:
        raise GridnavError(f"{path}: the demo wrote an invalid file: {problems[0]}")
    preview = out / f"{scene.stem}_preview.png"
    write_preview(path, preview)
    echo(f"{path}: valid; preview in {preview}")
    return summary(path)
