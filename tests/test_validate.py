"""Each validator rule fires on a file crafted to break exactly that rule."""

import h5py
import numpy as np
import pytest
from conftest import make_grid

from gridnav.data.dataset import write_grid
from gridnav.data.schema import BACKWARD, FORWARD, TURN_LEFT, TURN_RIGHT
from gridnav.data.validate import validate


def replace(f, name, data, **kw):
    del f[name]
    f.create_dataset(name, data=data, **kw)


def set_attr(group, name, value):
    def edit(f):
        f[group].attrs[name] = value
    return edit


def edit_dataset(name, fn):
    def edit(f):
        data = f[name][()]
        fn(data)
        f[name][...] = data
    return edit


def drop_view0(valid):
    valid[4, 0] = False


def wrong_distance(d):
    d[0, 5] += 2


def nonzero_diagonal(d):
    d[2, 2] = 1


def index_out_of_range(nxt):
    nxt[3, FORWARD] = 10_000


def left_not_undone(nxt):
    nxt[0, TURN_RIGHT], nxt[0, TURN_LEFT] = nxt[0, TURN_LEFT], nxt[0, TURN_RIGHT]


def blocked_turn(nxt):
    nxt[1, TURN_LEFT] = -1


def forward_backward_not_inverse(nxt):
    # state 0 at (0, 0) facing +x moves to (1, 0); make backward from there lead elsewhere
    t = nxt[0, FORWARD]
    nxt[t, BACKWARD] = nxt[t, TURN_LEFT]


def forward_off_heading(nxt):
    s = np.flatnonzero(nxt[:, FORWARD] >= 0)[0]
    nxt[s, FORWARD] = nxt[s, TURN_LEFT]


def pose_off_grid(pose):
    pose[6, 0] += 0.2


def yaw_off(pose):
    pose[6, 2] += 0.3


CASES = {
    "schema name": (set_attr("/", "schema", "other.format"), "not a gridnav grid file"),
    "newer version": (set_attr("/", "schema_version", "2.0"), "newer than what this gridnav reads"),
    "bad version": (set_attr("/", "schema_version", "one"), "expected 'MAJOR.MINOR'"),
    "missing attribute": (lambda f: f.attrs.__delitem__("env_name"), "root attribute 'env_name' is missing"),
    "bad source": (set_attr("/", "source", "film"), "source is 'film'"),
    "bad step": (set_attr("/", "grid_step_m", -1.0), "grid_step_m is"),
    "action names": (set_attr("/", "action_names", ["forward", "turn_left", "backward", "turn_right"]),
                     "action_names is"),
    "provenance": (set_attr("/", "provenance", "{not json"), "provenance is not valid JSON"),
    "missing dataset": (lambda f: f.__delitem__("graph/next_state"), "dataset 'graph/next_state' is missing"),
    "dtype": (lambda f: replace(f, "states/rotation", f["states/rotation"][()].astype(np.int64)),
              "states/rotation has dtype int64, expected uint8"),
    "N mismatch": (lambda f: replace(f, "states/pose", f["states/pose"][:-1]), "states/pose has shape"),
    "K mismatch": (lambda f: replace(f, "observations/valid", f["observations/valid"][:, :1]),
                   "observations/valid has shape"),
    "camera size": (set_attr("camera", "width", 99), "camera width is 99"),
    "missing camera attr": (lambda f: f["camera"].attrs.__delitem__("fovy_deg"), "camera attribute 'fovy_deg'"),
    "noise model": (set_attr("noise", "model", "perlin"), "noise model is 'perlin'"),
    "index range": (edit_dataset("graph/next_state", index_out_of_range), "must hold -1 or a state"),
    "left then right": (edit_dataset("graph/next_state", left_not_undone), "turn_left then turn_right"),
    "blocked turn": (edit_dataset("graph/next_state", blocked_turn), "turns always succeed"),
    "forward/backward": (edit_dataset("graph/next_state", forward_backward_not_inverse), "backward"),
    "move heading": (edit_dataset("graph/next_state", forward_off_heading), "forward must lead to the cell ahead"),
    "view 0": (edit_dataset("observations/valid", drop_view0), "view 0 must be valid"),
    "shortest path": (edit_dataset("graph/shortest_path", wrong_distance), "breadth-first search"),
    "diagonal": (edit_dataset("graph/shortest_path", nonzero_diagonal), "0 on the diagonal"),
    "pose grid": (edit_dataset("states/pose", pose_off_grid), "origin + cell * grid_step_m"),
    "pose yaw": (edit_dataset("states/pose", yaw_off), "yaw must be rotation * 90 degrees"),
    "unwritten chunks": (lambda f: replace(f, "observations/rgb", None, shape=f["observations/rgb"].shape,
                                           dtype=np.uint8, chunks=(1,) + f["observations/rgb"].shape[1:]),
                         "chunks were written"),
    "bad depth": (lambda f: f.create_dataset("observations/depth", data=np.zeros((3, 3), np.float32)),
                  "observations/depth has shape"),
    "bad occupancy": (lambda f: f.create_dataset("map/occupancy", data=np.zeros((4, 4), np.uint8))
                      .attrs.__setitem__("origin", [0.0, 0.0]), "attribute 'resolution'"),
}


@pytest.mark.parametrize("case", CASES)
def test_each_rule_fires(grid_file, case):
    edit, expected = CASES[case]
    with h5py.File(grid_file, "r+") as f:
        edit(f)
    problems = validate(grid_file)
    assert problems, f"{case}: no problem reported"
    assert any(expected in p for p in problems), problems
    if case not in ("left then right", "forward/backward", "move heading", "missing dataset"):
        assert len(problems) == 1, problems


def test_valid_file_passes(grid_file):
    assert validate(grid_file) == []


def test_optional_keys_are_not_required(tmp_path):
    grid = make_grid(depth=True)
    path = tmp_path / "g.h5"
    write_grid(path, grid)
    assert validate(path) == []
    with h5py.File(path, "r+") as f:
        del f["observations/depth"]
    assert validate(path) == []


def test_minor_versions_are_accepted(grid_file):
    with h5py.File(grid_file, "r+") as f:
        f.attrs["schema_version"] = "1.7"
    assert validate(grid_file) == []


def test_not_hdf5_and_truncated(tmp_path, grid_file):
    text = tmp_path / "notes.h5"
    text.write_text("hello")
    assert "not an HDF5 file" in validate(text)[0]
    data = grid_file.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    assert "truncated or corrupt" in validate(cut)[0]
    assert validate(tmp_path / "absent.h5") == ["no such file"]


def test_absurd_shape_is_caught_without_reading_it(tmp_path, grid_file):
    with h5py.File(grid_file, "r+") as f:
        replace(f, "states/cell", None, shape=(10**10, 2), dtype=np.int32, chunks=(4096, 2))
    problems = validate(grid_file)
    assert any("states/cell declares (10000000000, 2) but only 0" in p for p in problems), problems
