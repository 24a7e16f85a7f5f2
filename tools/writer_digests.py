"""The SHA-256 of what each of gridnav's writers writes from fixed inputs, to compare two
revisions byte for byte (a refactor that keeps the files must keep these).

    python tools/writer_digests.py OUT               # this checkout
    PYTHONPATH=OTHER python OTHER/tools/writer_digests.py OUT2   # another one, then diff

Writes into the folder OUT: GridWriter directly (every optional part: depth, occupancy, a
card, gaussian noise) and write_grid of it reloaded (lzf, given distances); render-scene of a
tiny inline scene whole and as two shards merged; export to and import-zhu from Zhu et al.'s
layout; import-real of a folder of generated photos. Needs the [render] extra (MuJoCo).
Provenance keeps file names only (no folders), so two OUT folders give the same digests.
"""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def gridnav(*args):
    result = subprocess.run([sys.executable, "-m", "gridnav", *map(str, args)], capture_output=True, text=True)
    if result.returncode:
        raise SystemExit(f"gridnav {' '.join(map(str, args))} failed:\n{result.stderr}")


def main(out: Path):
    # the import paths of the flat layout, which every revision has (gridnav.moved keeps them)
    from gridnav.card import Card
    from gridnav.dataset import Camera, GridWriter, Noise, Occupancy, load_grid, write_grid
    from gridnav.grid import build_grid, nominal_poses
    from scenes import ROOM  # tests/scenes.py

    out.mkdir(parents=True, exist_ok=True)
    graph = build_grid(np.ones((3, 2), bool))
    pose = nominal_poses(graph.cell, graph.rotation, grid_step=0.5)
    rng = np.random.default_rng(0)
    with GridWriter(out / "writer.h5", env_name="a", source="sim", grid_step_m=0.5, cell=graph.cell,
                    rotation=graph.rotation, pose=pose, next_state=graph.next_state,
                    camera=Camera.pinhole(8, 6, 60, 0.3), num_views=2, noise=Noise("gaussian", 0.1, 2, 3),
                    provenance={"x": 1}, depth=True, card=Card(title="T", license="MIT"),
                    occupancy=Occupancy(np.full((4, 5), 255, np.uint8), (0.0, 1.0), 0.25)) as writer:
        for s in range(graph.num_states):
            writer.write_views(s, rng.integers(0, 255, (1, 2, 6, 8, 3), dtype=np.uint8),
                               np.repeat(pose[s:s + 1, None], 2, 1), None, rng.random((1, 2, 6, 8), dtype=np.float32))
    write_grid(out / "write_grid.h5", load_grid(out / "writer.h5"), compression="lzf")
    (out / "room.xml").write_text(ROOM)
    render = ["--size", "16x16", "--samples", "2", "--workers", "1"]
    gridnav("render-scene", out / "room.xml", "-o", out / "render.h5", *render)
    for shard in (1, 2):
        gridnav("render-scene", out / "room.xml", "-o", out / f"shard{shard}.part.h5", *render, "--shard", f"{shard}/2")
    gridnav("merge", out / "shard1.part.h5", out / "shard2.part.h5", "-o", out / "merged.h5")
    gridnav("export", out / "render.h5", "--format", "zhu2017", "-o", out / "export.zhu.h5")
    gridnav("import-zhu", out / "export.zhu.h5", "-o", out / "import_zhu.h5", "--grid-step", "0.5")
    photos = out / "photos"
    photos.mkdir(exist_ok=True)
    for x in range(2):
        for yaw in (0, 90, 180, 270):
            cv2.imwrite(str(photos / f"{x}_0_{yaw}.png"), np.full((8, 8, 3), 40 * x + yaw // 10, np.uint8))
    gridnav("import-real", photos, "-o", out / "import_real.h5", "--grid-step", "0.5", "--pattern",
            "{x}_{y}_{yaw}.png", "--size", "8x8")
    for path in sorted(out.glob("*.h5")):
        print(f"{path.name:<22} {hashlib.sha256(path.read_bytes()).hexdigest()}")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    os.environ.pop("GRIDNAV_FULL_PATHS", None)
    main(Path(sys.argv[1]))
