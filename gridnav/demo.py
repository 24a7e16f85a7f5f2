"""``gridnav demo``: the main job on bundled defaults, end to end on this machine.

It builds a small grid environment from a bundled floor plan: the plan becomes a MuJoCo
scene (a textured floor, coloured wall blocks), its free cells become the grid (four
rotations each, all-pairs shortest paths), every state gets a noise-free view 0 and
``views - 1`` noisy views rendered headlessly, and the file is written atomically,
validated, summarised and previewed. Later issues extend this job to render → train →
evaluate on the bundled scenes.
"""

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The bundled floor plan: '#' a wall block, '.' a free cell; row 0 is the largest y.
FLOOR_PLAN = """
##########
#....#...#
#.##.#.#.#
#.#......#
#...##.#.#
##.....#.#
#..#.....#
##########
"""

#: One colour per wall block, cycled, so that views at different places differ.
WALL_COLOURS = ((0.80, 0.30, 0.25), (0.25, 0.55, 0.80), (0.85, 0.75, 0.30), (0.35, 0.70, 0.40),
                (0.65, 0.40, 0.75), (0.90, 0.55, 0.20), (0.55, 0.55, 0.55))


@dataclass
class DemoConfig:
    """Options of ``gridnav demo`` (one source of defaults)."""

    out: Path = Path("runs/demo")
    grid_step_m: float = 0.5
    size: int = 64
    views: int = 3
    noise_ratio: float = 0.1
    fovy_deg: float = 60.0
    camera_height_m: float = 0.25
    seed: int = 0


def parse_plan(plan: str) -> np.ndarray:
    """(nx, ny) bool free mask of a text floor plan, ``free[i, j]`` for column i, row from the bottom j."""
    rows = [line for line in plan.strip("\n").splitlines() if line.strip()]
    width = max(len(r) for r in rows)
    chars = np.array([list(r.ljust(width, "#")) for r in rows])
    return (chars == ".")[::-1].T


def plan_mjcf(free: np.ndarray, step: float) -> str:
    """An MJCF scene of the plan: cell (i, j) centred at (i·step, j·step), walls 1 m high."""
    nx, ny = free.shape
    walls = []
    for k, (i, j) in enumerate(np.argwhere(~free)):
        r, g, b = WALL_COLOURS[(i * 3 + j * 5) % len(WALL_COLOURS)]
        walls.append(f'<geom type="box" pos="{i * step} {j * step} 0.5" size="{step / 2} {step / 2} 0.5" '
                     f'rgba="{r} {g} {b} 1"/>')
    centre = ((nx - 1) * step / 2, (ny - 1) * step / 2)
    return f"""<mujoco model="demo">
  <visual><global offwidth="256" offheight="256"/><quality shadowsize="0"/></visual>
  <asset>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.75 0.72 0.65" rgb2="0.45 0.42 0.38"
             width="128" height="128"/>
    <material name="floor" texture="floor" texrepeat="{nx} {ny}"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.9 0.9 0.95" rgb2="0.6 0.65 0.7"
             width="64" height="64"/>
  </asset>
  <worldbody>
    <light pos="{centre[0]} {centre[1]} 3" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" pos="{centre[0]} {centre[1]} 0" size="{nx * step} {ny * step} 0.1"
          material="floor"/>
    {chr(10).join('    ' + w for w in walls).strip()}
  </worldbody>
</mujoco>"""


def run_demo(config: DemoConfig, echo=print) -> dict:
    """Build, render, write, validate and preview the demo grid; returns the file's summary."""
    from .render import ViewRenderer, select_gl

    select_gl("egl")
    import mujoco

    from .dataset import Camera, GridWriter, Noise
    from .grid import build_grid, nominal_poses
    from .preview import write_preview
    from .summary import summary
    from .validate import validate

    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    free = parse_plan(FLOOR_PLAN)
    graph = build_grid(free)
    step = config.grid_step_m
    pose = nominal_poses(graph.cell, graph.rotation, step)
    n, k = graph.num_states, config.views
    rng = np.random.default_rng(config.seed)
    view_pose = np.repeat(pose[:, None], k, axis=1)
    view_pose[:, 1:, :2] += rng.normal(0.0, step * config.noise_ratio, (n, k - 1, 2)).astype(np.float32)
    xml = plan_mjcf(free, step)
    (out / "demo_scene.xml").write_text(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    camera = Camera.pinhole(config.size, config.size, config.fovy_deg, config.camera_height_m)
    noise = Noise("gaussian" if k > 1 and config.noise_ratio > 0 else "none", config.noise_ratio, 0.0, config.seed)
    provenance = {"command": "gridnav demo", "config": {key: str(v) for key, v in vars(config).items()},
                  "floor_plan": FLOOR_PLAN, "renderer": "mujoco " + mujoco.__version__, "gl": "egl"}
    path = out / "demo.h5"
    with ViewRenderer(model, config.size, config.size, config.fovy_deg) as renderer, \
            GridWriter(path, env_name="demo", source="sim", grid_step_m=step, cell=graph.cell,
                       rotation=graph.rotation, pose=pose, next_state=graph.next_state, camera=camera,
                       num_views=k, noise=noise, provenance=provenance) as writer:
        for s in range(n):
            views = np.stack([renderer.render(x, y, yaw, config.camera_height_m) for x, y, yaw in view_pose[s]])
            writer.write_views(s, views[None], view_pose[s:s + 1])
    seconds = time.perf_counter() - start
    problems = validate(path)
    if problems:
        from .errors import GridnavError

        raise GridnavError(f"{path}: the demo wrote an invalid file: {problems[0]}")
    write_preview(path, out / "demo_preview.png")
    facts = summary(path)
    echo(f"wrote {path}: {n} states ({facts['cells']} cells), {n * k} views of {config.size}x{config.size} "
         f"in {seconds:.1f} s; valid")
    echo(f"wrote {out / 'demo_preview.png'}")
    return facts
