"""gridnav import-kulhanek: the compiled grid datasets of Kulhánek et al. 2021, from a file the
test writes in their layout (scripts/compile_grid_dataset.py of jkulhanek/robot-visual-navigation)."""

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.data.dataset import GridFile
from gridnav.data.schema import FORWARD, TURN_LEFT
from gridnav.data.validate import validate

STEP = 0.2


def write_compiled(path, cells, *, shots=2, missing=(), size=16, renders=3, groups=("16x16",), seed=0):
    """Their layout: grid (X, Y, 4, 10) of image indices, positions (M, 6), HxW/images and depths,
    augmented_images and augmented_depths. Cell (i, j) is at x = (i - 2)·0.2, y = (j - 3)·0.2 as
    in their script; ``missing`` lists (i, j, r) headings without images."""
    rng = np.random.default_rng(seed)
    nx, ny = max(c[0] for c in cells) + 1, max(c[1] for c in cells) + 1
    grid = np.full((nx, ny, 4, 10), -1, np.int32)
    positions = []
    for i, j in cells:
        for r in range(4):
            if (i, j, r) in missing:
                continue
            for s in range(shots if (i + j + r) % 2 == 0 else 1):  # some headings have fewer shots
                grid[i, j, r, s] = len(positions)
                yaw = (r * np.pi / 2 + np.pi) % (2 * np.pi) - np.pi  # their yaw: -pi..pi
                positions.append([(i - 2) * STEP + rng.normal(0, 0.02 * (s + 1)), (j - 3) * STEP + rng.normal(0, 0.01),
                                  yaw + rng.normal(0, 0.05), 0, 0, 0])
    m = len(positions)
    with h5py.File(path, "w") as f:
        f["grid"] = grid
        f["positions"] = np.asarray(positions, np.float32)
        for group in groups:
            h, w = (int(v) for v in group.split("x"))
            images = np.stack([np.full((h, w, 3), 1 + index % 250, np.uint8) for index in range(m)])
            f[f"{group}/images"] = images
            f[f"{group}/depths"] = (np.arange(m, dtype=np.uint16)[:, None, None] * 10 + 500).repeat(h, 1).repeat(w, 2)
            f[f"{group}/augmented_images"] = np.stack([images + k for k in range(renders)], axis=1)
            f[f"{group}/augmented_depths"] = np.stack([f[f"{group}/depths"][()]] * renders, axis=1)
    return grid


CELLS = [(i, j) for i in range(2, 6) for j in range(3, 5)] + [(6, 3)]


def test_their_grid_becomes_states_views_and_moves(tmp_path):
    source = tmp_path / "office_compiled.hdf5"
    grid = write_compiled(source, CELLS, missing={(6, 3, 2)})  # cell (6, 3) lacks heading 2: left out
    out = tmp_path / "office.h5"
    result = CliRunner().invoke(main, ["import-kulhanek", str(source), "-o", str(out), "--license", "CC-BY-4.0"])
    assert result.exit_code == 0, result.output
    assert "32 states, 2 views per state" in result.output and "1 cells lacked a heading" in result.output
    assert validate(out) == []
    with GridFile(out) as f:
        assert f.env_name == "office" and f.source == "real" and f.card.license == "CC-BY-4.0"
        assert abs(f.grid_step_m - STEP) < 1e-3 and f.num_views == 2 and f.image_size == (16, 16)
        cells = {tuple(c) for c in f.cell.tolist()}
        assert cells == set(CELLS) - {(6, 3)}
        valid, views = f.valid(), f.rgb[()]
        for s, (c, r) in enumerate(zip(f.cell.tolist(), f.rotation.tolist())):
            theirs = grid[c[0], c[1], r]
            theirs = theirs[theirs >= 0]
            assert valid[s].sum() == len(theirs)  # every photo of the heading, the rest marked invalid
            assert views[s, 0, 0, 0, 0] == 1 + theirs[0] % 250  # view 0: their nearest image
        # their heading r faces +x, +y, -x, -y and left is r + 1: gridnav's convention
        s = next(s for s, (c, r) in enumerate(zip(f.cell.tolist(), f.rotation.tolist())) if c == [2, 3] and r == 0)
        after = f.next_state[s, FORWARD]
        assert f.cell[after].tolist() == [3, 3] and f.rotation[f.next_state[s, TURN_LEFT]] == 1
        # nominal poses: cell (2, 3) is their origin (x = (i - 2)·0.2, y = (j - 3)·0.2)
        assert np.allclose(f.pose[s], [0, 0, 0], atol=0.02)


def test_augmented_renderings_and_depth(tmp_path):
    source = tmp_path / "room_compiled.hdf5"
    write_compiled(source, CELLS)
    out = tmp_path / "room.h5"
    result = CliRunner().invoke(main, ["import-kulhanek", str(source), "-o", str(out), "--images", "augmented_images",
                                       "--renders", "2", "--depth"])
    assert result.exit_code == 0, result.output
    with GridFile(out) as f:
        assert f.num_views == 4  # 2 photos x 2 renderings
        valid = f.valid()
        first = f.views(0)
        assert int(first[1, 0, 0, 0]) == int(first[0, 0, 0, 0]) + 1  # the second rendering of the same photo
        depth = f.depth[0, 0]
        assert depth.dtype == np.float32 and 0.4 < depth.mean() < 2  # uint16 millimetres -> metres
        assert valid[0, :2].all()
    assert validate(out) == []


@pytest.mark.parametrize("damage, message", [
    (lambda f: f.__delitem__("positions"), "'positions' is missing"),
    (lambda f: f["grid"].__setitem__((2, 3, 0, 0), 10_000), "is not an image index"),
    (lambda f: f["grid"].__setitem__((slice(None), slice(None), 1), -1), "no cell has images at all four headings"),
    (lambda f: f.create_group("32x32"), "pick one with --size"),
])
def test_damaged_files_are_one_line_and_write_nothing(tmp_path, damage, message):
    source = tmp_path / "x_compiled.hdf5"
    write_compiled(source, CELLS)
    with h5py.File(source, "r+") as f:
        damage(f)
    out = tmp_path / "x.h5"
    result = CliRunner().invoke(main, ["import-kulhanek", str(source), "-o", str(out)])
    assert result.exit_code == 1 and message in result.output and str(source) in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".*partial*"))


def test_options_out_of_range_are_refused(tmp_path):
    source = tmp_path / "x_compiled.hdf5"
    write_compiled(source, CELLS, renders=3)
    result = CliRunner().invoke(main, ["import-kulhanek", str(source), "-o", str(tmp_path / "x.h5"), "--images",
                                       "augmented_images", "--renders", "5"])
    assert result.exit_code == 1 and "3 renderings" in result.output
    result = CliRunner().invoke(main, ["import-kulhanek", str(source), "-o", str(source)])
    assert result.exit_code == 1 and "destroy the input" in result.output


@pytest.mark.slow
def test_imported_rooms_train_as_any_grid_file(tmp_path):
    files = []
    for seed, name in ((0, "lab"), (1, "office")):
        source = tmp_path / f"{name}_compiled.hdf5"
        write_compiled(source, CELLS, seed=seed, size=40, groups=("40x40",))
        out = tmp_path / f"{name}.h5"
        assert CliRunner().invoke(main, ["import-kulhanek", str(source), "-o", str(out)]).exit_code == 0
        files.append(str(out))
    result = CliRunner().invoke(main, ["train", "--data", *files, "--out", str(tmp_path / "run"), "--steps", "200",
                                       "--workers", "1", "--envs-per-worker", "2", "--image-size", "40",
                                       "--pretrain-samples", "0", "--no-progress"])
    assert result.exit_code == 0, result.output
