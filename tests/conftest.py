"""Shared fixtures: tiny hand-made grids written through the schema writer."""

from pathlib import Path

import numpy as np
import pytest

from gridnav.data.dataset import Camera, Grid, Noise, write_grid
from gridnav.data.grid import build_grid, nominal_poses, shortest_paths

#: An L-shaped room, asymmetric so that axis mix-ups show: x along the first index.
L_ROOM = np.array([
    [1, 1, 1],
    [1, 0, 0],
    [1, 0, 0],
    [1, 1, 0],
], dtype=bool)


def make_grid(free=L_ROOM, *, views: int = 2, size: int = 8, step: float = 0.5, origin=(1.0, -2.0),
              depth: bool = False, seed: int = 0, name: str = "tiny", blocked=None) -> Grid:
    """A Grid over ``free`` whose views are seeded noise images (content does not matter here)."""
    graph = build_grid(free, blocked=blocked)
    n = graph.num_states
    rng = np.random.default_rng(seed)
    pose = nominal_poses(graph.cell, graph.rotation, step, origin)
    view_pose = np.repeat(pose[:, None], views, axis=1)
    view_pose[:, 1:, :2] += rng.normal(0, 0.05, (n, views - 1, 2)).astype(np.float32)
    valid = np.ones((n, views), dtype=bool)
    valid[1::3, views - 1] = views < 2  # some states lack their last shot, as real data can
    return Grid(
        env_name=name, source="sim", grid_step_m=step, cell=graph.cell, rotation=graph.rotation, pose=pose,
        next_state=graph.next_state,
        shortest_path=shortest_paths(graph.cell, graph.rotation, graph.next_state),
        rgb=rng.integers(0, 256, (n, views, size, size, 3), dtype=np.uint8), view_pose=view_pose, valid=valid,
        camera=Camera.pinhole(size, size, 60.0, 0.25), noise=Noise("gaussian", 0.1, 0.0, seed),
        provenance={"command": "tests", "seed": seed},
        depth=rng.uniform(0.1, 5, (n, views, size, size)).astype(np.float32) if depth else None,
    )


@pytest.fixture
def grid_file(tmp_path):
    """Path of a valid tiny grid file."""
    path = tmp_path / "tiny.h5"
    write_grid(path, make_grid())
    return path


#: The real photos and calibration the importer's tests use (read-only, beside the checkout).
REAL_FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "real"
#: The public test meshes the mesh importer's tests use (read-only, beside the checkout).
MESH_FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "meshes"


def pytest_report_header(config):
    lines = []
    for folder, what, tests in ((REAL_FIXTURES, "real-photo", "tests/test_real.py"),
                                (MESH_FIXTURES, "mesh", "the fixture cases of tests/test_sim_import_mesh.py")):
        lines.append(f"{what} fixtures: {folder}" if folder.is_dir() else
                     f"WARNING: no {what} fixtures at {folder}: {tests} are skipped")
    return lines


def pytest_terminal_summary(terminalreporter):
    for folder, tests in ((REAL_FIXTURES, "tests/test_real.py was"),
                          (MESH_FIXTURES, "the fixture cases of tests/test_sim_import_mesh.py were")):
        if not folder.is_dir():
            terminalreporter.write_line(f"WARNING: {tests} skipped: no fixtures at {folder}", yellow=True, bold=True)


def tiny_run(folder, **options):
    """(run folder, its grid file): a tiny MERLIN run on the L room at 40x40, one A3C worker."""
    from merlin.config import TrainConfig
    from merlin.trainer import train

    data = folder / "room.h5"
    write_grid(data, make_grid(views=2, size=40, seed=0, name="room"))
    run = folder / "run"
    train(TrainConfig(data=[str(data)], workers=1, envs_per_worker=2, image_size=40, feature_dim=32,
                      **({"pretrain_samples": 0} | options)), run,
          progress=False, echo=lambda *_: None)
    return run, data


@pytest.fixture(scope="session")
def target_run(tmp_path_factory):
    """A tiny run (:func:`tiny_run`) trained toward one fixed target, state 3."""
    return tiny_run(tmp_path_factory.mktemp("target_run"), steps=300, hidden=16, max_steps=12, targets=[[3]])
