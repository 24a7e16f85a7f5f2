"""Appearance randomisation (render-scene --randomize): seeded per view, recorded in the file,
changing the looks but never the geometry, from disjoint train and test texture pools."""

import importlib.util

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.dataset import load_grid, write_grid
from gridnav.data.layout import Appearance
from gridnav.data.parts import PartWriter, merge_parts
from gridnav.data.validate import validate
from gridnav.sim.textures import pool_recipes, recipe_image
from scenes import write_scene

needs_mujoco = pytest.mark.skipif(importlib.util.find_spec("mujoco") is None,
                                  reason="needs MuJoCo (the [render] extra)")
SMALL = ["--size", "24x24", "--samples", "2", "--no-progress"]


def render(tmp_path, name, *args):
    out = tmp_path / name
    result = CliRunner().invoke(main, ["render-scene", str(write_scene(tmp_path)), "-o", str(out), *SMALL, *args])
    assert result.exit_code == 0, result.output
    return out


def recorded(**options):
    grid = make_grid(**options)
    n, k = grid.rgb.shape[:2]
    grid.appearance = Appearance(["light0.diffuse.r", "material:wall.pool_texture"], ["lights", "textures"], "test",
                                 3, pool_recipes(1, 2))
    grid.appearance_values = np.random.default_rng(0).uniform(0, 1, (n, k, 2)).astype(np.float32)
    return grid


def test_the_two_pools_are_disjoint_sets_of_textures():
    train, test = pool_recipes(0, 24), pool_recipes(1, 24)
    assert len({str(r) for r in train} | {str(r) for r in test}) == 48
    train_images = {recipe_image(r).tobytes() for r in train}
    assert not train_images & {recipe_image(r).tobytes() for r in test} and len(train_images) == 24
    assert recipe_image(train[3]).shape == (128, 128, 3) and (recipe_image(train[3]) == recipe_image(train[3])).all()


def test_the_record_round_trips_merges_and_is_validated(tmp_path):
    grid = recorded()
    path = tmp_path / "a.h5"
    write_grid(path, grid)
    assert validate(path) == []
    loaded = load_grid(path)
    assert loaded.appearance == grid.appearance and np.array_equal(loaded.appearance_values, grid.appearance_values)
    with h5py.File(path, "r") as f:  # plain h5py: names beside values
        item = f["observations/appearance"]
        assert list(item.attrs["columns"]) == ["light0.diffuse.r", "material:wall.pool_texture"]
        assert item.attrs["pool"] == "test"
    n = grid.num_states
    header = grid.header
    parts = []
    for index, (start, stop) in enumerate([(0, 7), (7, n)]):
        parts.append(tmp_path / f"p{index}.h5")
        with PartWriter(parts[-1], header, start, stop, 2) as part:
            part.write_views(0, grid.rgb[start:stop], grid.view_pose[start:stop], None, None, None, None,
                             grid.appearance_values[start:stop])
    merge_parts(parts, tmp_path / "m.h5", echo=lambda line: None)
    assert np.array_equal(load_grid(tmp_path / "m.h5").appearance_values, grid.appearance_values)


@pytest.mark.parametrize("damage, message", [
    (lambda f: f["observations/appearance"].attrs.__setitem__("columns", ["a"]), "names 1"),
    (lambda f: f["observations/appearance"].attrs.__setitem__("pool", "val"), "pool is 'val'"),
    (lambda f: f["observations/appearance"].attrs.__setitem__("kinds", ["fog"]), "kinds are ['fog']"),
    (lambda f: f["observations/appearance"].__setitem__((3, 0, 1), np.nan), "must be finite for every valid view"),
    (lambda f: f["observations/appearance"].attrs.__delitem__("seed"), "attribute 'seed' is missing"),
])
def test_validate_names_a_bad_appearance_record(tmp_path, damage, message):
    path = tmp_path / "a.h5"
    write_grid(path, recorded())
    with h5py.File(path, "r+") as f:
        damage(f)
    problems = validate(path)
    assert any(message in p for p in problems), problems


@needs_mujoco
@pytest.mark.slow
def test_randomised_views_are_seeded_recorded_and_change_looks_not_geometry(tmp_path):
    plain = render(tmp_path, "plain.h5", "--segmentation", "--depth")
    a = render(tmp_path, "a.h5", "--segmentation", "--depth", "--randomize", "lights,materials,textures")
    again = render(tmp_path, "again.h5", "--segmentation", "--depth", "--randomize", "lights,materials,textures",
                   "--workers", "2")
    other = render(tmp_path, "test.h5", "--randomize", "textures", "--randomize-pool", "test")
    for path in (a, again, other):
        assert validate(path) == [], path
    plain, a, again, other = (load_grid(p) for p in (plain, a, again, other))
    assert np.array_equal(a.rgb, again.rgb) and np.array_equal(a.appearance_values, again.appearance_values)
    assert (a.rgb != plain.rgb).any(axis=(2, 3, 4)).mean() > 0.9  # nearly every view looks different
    assert np.array_equal(a.instance, plain.instance) and np.array_equal(a.depth, plain.depth)  # the same geometry
    columns = a.appearance.columns
    assert a.appearance.kinds == ["lights", "materials", "textures"] and a.appearance.pool == "train"
    assert len(columns) == a.appearance_values.shape[2] and "light0.diffuse.r" in columns
    texture = a.appearance_values[..., columns.index("material:tiles.pool_texture")]
    assert 0.3 < (texture >= 0).mean() < 0.7 and set(np.unique(texture)) <= set(range(-1, 24))  # half swapped
    assert (a.appearance_values[:, 0] != a.appearance_values[:, 1]).any(axis=1).all()  # each view its own draw
    light = a.appearance_values[..., columns.index("light0.diffuse.r")]
    assert light.std() > 0.05 and abs(light.mean() - 0.7) < 0.1  # MuJoCo's default 0.7, scaled by about 1 +- 0.6
    recipes = {str(r) for r in other.appearance.recipes}
    assert other.appearance.pool == "test" and not recipes & {str(r) for r in a.appearance.recipes}


@needs_mujoco
def test_a_bad_randomize_option_is_one_line_and_writes_nothing(tmp_path):
    scene = write_scene(tmp_path)
    for args, message in ((["--randomize", "fog"], "unknown kind 'fog'"),
                          (["--randomize", "textures", "--randomize-pool", "val"], "'val' is not one of")):
        result = CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(tmp_path / "x.h5"), *SMALL, *args])
        assert result.exit_code != 0 and message in result.output and "Traceback" not in result.output
    assert not (tmp_path / "x.h5").exists()
