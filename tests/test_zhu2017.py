import h5py
import numpy as np
import pytest
from conftest import make_grid

from gridnav.data.dataset import load_grid, write_grid
from gridnav.data.formats.zhu2017 import export_zhu, import_zhu
from gridnav.data.schema import HEADINGS
from gridnav.data.validate import validate
from gridnav.errors import GridnavError


@pytest.fixture
def exported(tmp_path):
    grid = make_grid(views=2)  # the asymmetric L-shaped room
    source = tmp_path / "grid.h5"
    write_grid(source, grid)
    out = tmp_path / "zhu.h5"
    export_zhu(source, out)
    return grid, out


def test_export_uses_zhu_keys_and_action_order(exported):
    grid, path = exported
    with h5py.File(path, "r") as f:
        np.testing.assert_array_equal(f["observation"][()], grid.rgb[:, 0])
        np.testing.assert_allclose(f["location"][()], grid.pose[:, :2])
        rotation = f["rotation"][()]
        graph = f["graph"][()]
        np.testing.assert_array_equal(f["shortest_path_distance"][()], grid.shortest_path)
    np.testing.assert_array_equal(rotation, grid.rotation.astype(int) * 90)
    # their order: forward, turn right, turn left, backward
    nxt = grid.next_state
    np.testing.assert_array_equal(graph, nxt[:, [0, 3, 2, 1]])
    # forward at rotation d degrees moves one cell towards (cos d, sin d); turn right is d - 90
    moved = graph[:, 0] >= 0
    direction = grid.cell[graph[moved, 0]] - grid.cell[moved]
    angle = np.radians(rotation[moved])
    np.testing.assert_array_equal(direction, np.column_stack([np.cos(angle), np.sin(angle)]).round())
    np.testing.assert_array_equal(rotation[graph[:, 1]], (rotation - 90) % 360)
    assert moved.any() and (graph[:, 3] >= 0).any()


def test_round_trip(exported, tmp_path):
    grid, path = exported
    back_path = tmp_path / "back.h5"
    result = import_zhu(path, back_path, env_name="tiny")
    assert result["distance_mismatches"] == 0 and not result["mirrored_y"]
    assert validate(back_path) == []
    back = load_grid(back_path)
    for name in ("cell", "rotation", "next_state", "shortest_path"):
        np.testing.assert_array_equal(getattr(back, name), getattr(grid, name), err_msg=name)
    np.testing.assert_allclose(back.pose, grid.pose, atol=1e-6)
    np.testing.assert_array_equal(back.rgb[:, 0], grid.rgb[:, 0])
    assert back.num_views == 1 and back.grid_step_m == grid.grid_step_m


def test_unity_convention_dump(tmp_path):
    """A dump in AI2-THOR's convention: 0 degrees faces +y (Unity z), angles grow clockwise,
    no shortest_path_distance, an extra resnet_feature key, and states in another order."""
    grid = make_grid()
    n = grid.num_states
    perm = np.random.default_rng(3).permutation(n)
    inverse = np.argsort(perm)
    nxt = grid.next_state[perm]
    nxt = np.where(nxt >= 0, inverse[np.maximum(nxt, 0)], -1)
    heading = HEADINGS[grid.rotation[perm]]
    unity_degrees = (np.degrees(np.arctan2(heading[:, 0], heading[:, 1])).round() % 360).astype(int)
    path = tmp_path / "thor.h5"
    with h5py.File(path, "w") as f:
        f["observation"] = grid.rgb[perm, 0]
        f["location"] = grid.pose[perm, :2]
        f["rotation"] = unity_degrees
        f["graph"] = nxt[:, [0, 3, 2, 1]]
        f["resnet_feature"] = np.zeros((n, 2048, 1), np.float32)
    out = tmp_path / "back.h5"
    result = import_zhu(path, out)
    assert result["distance_mismatches"] is None
    assert validate(out) == []
    back = load_grid(out)
    np.testing.assert_array_equal(back.shortest_path, grid.shortest_path[np.ix_(perm, perm)])
    np.testing.assert_array_equal(back.rotation, grid.rotation[perm])


def test_mirrored_frame_is_flipped(tmp_path):
    """Locations given in a left-handed frame (y flipped): turn left goes clockwise there."""
    grid = make_grid()
    path = tmp_path / "mirror.h5"
    with h5py.File(path, "w") as f:
        f["observation"] = grid.rgb[:, 0]
        f["location"] = grid.pose[:, :2] * [1, -1]
        f["rotation"] = grid.rotation.astype(int) * 90
        f["graph"] = grid.next_state[:, [0, 3, 2, 1]]
    out = tmp_path / "back.h5"
    assert import_zhu(path, out)["mirrored_y"]
    assert validate(out) == []
    np.testing.assert_array_equal(load_grid(out).shortest_path, grid.shortest_path)


def test_bad_dumps(tmp_path, grid_file):
    with pytest.raises(GridnavError, match="missing observation"):
        import_zhu(grid_file, tmp_path / "x.h5")
    path = tmp_path / "bad.h5"
    with h5py.File(path, "w") as f:
        f["observation"] = np.zeros((4, 2, 2, 3), np.uint8)
        f["location"] = np.zeros((4, 2))
        f["rotation"] = np.arange(4) * 90
        f["graph"] = np.full((3, 4), -1)
    with pytest.raises(GridnavError, match=r"graph has shape \(3, 4\), expected \(N, 4\) with N = 4"):
        import_zhu(path, tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()
