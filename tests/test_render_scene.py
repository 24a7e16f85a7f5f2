import os
import subprocess
import sys

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from gridnav.cli import main
from gridnav.data.dataset import GridFile, load_grid
from gridnav.data.validate import validate
from gridnav.sim.render import probe_gl
from gridnav.sim.render_scene import noisy_view_poses
from scenes import ROOM, ROOM_FREE_TOP_DOWN, write_scene

SMALL = ["--size", "32x32", "--samples", "3", "--no-progress"]


def render(tmp_path, *args, name="out.h5"):
    scene = write_scene(tmp_path)
    out = tmp_path / name
    result = CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(out), *SMALL, *map(str, args)])
    return result, out


@pytest.mark.parametrize("model", ["gaussian", "uniform"])
def test_noise_statistics(model):
    step, ratio, yaw = 0.5, 0.2, 10.0
    pose = np.zeros((2000, 3), dtype=np.float32)
    views = noisy_view_poses(pose, 6, model, step * ratio, yaw, seed=1)
    np.testing.assert_array_equal(views[:, 0], pose)  # view 0 is nominal
    offset = views[:, 1:].reshape(-1, 3)
    scale = step * ratio
    if model == "gaussian":  # 10,000 draws: the sample std is within 3% of αρ
        np.testing.assert_allclose(offset[:, :2].std(axis=0), scale, rtol=0.03)
        np.testing.assert_allclose(np.degrees(offset[:, 2]).std(), yaw, rtol=0.03)
    else:
        assert np.abs(offset[:, :2]).max() <= scale + 1e-6
        np.testing.assert_allclose(offset[:, :2].std(axis=0), scale / np.sqrt(3), rtol=0.03)
        assert np.abs(np.degrees(offset[:, 2])).max() <= yaw + 1e-4
    assert np.abs(offset[:, :2].mean(axis=0)).max() < 0.01 * step


def test_render_scene_writes_a_valid_grid(tmp_path):
    result, out = render(tmp_path, "--noise-ratio", 0.2, "--depth", "--size", "48x40")
    assert result.exit_code == 0, result.output
    assert "44 states, 132 views of 48x40" in result.output and "views/s" in result.output
    assert validate(out) == []
    grid = load_grid(out)
    assert grid.rgb.shape == (44, 3, 40, 48, 3) and grid.depth.shape == (44, 3, 40, 48)
    np.testing.assert_array_equal(_free(grid).T[::-1], ROOM_FREE_TOP_DOWN)
    np.testing.assert_allclose(grid.view_pose[:, 0], grid.pose)
    assert np.abs(grid.view_pose[:, 1:, :2] - grid.pose[:, None, :2]).max() > 0
    assert grid.rgb.std() > 10 and 0 < np.median(grid.depth) < 2.5
    assert grid.noise.model == "gaussian" and grid.noise.ratio == 0.2
    assert grid.provenance["options"]["noise_ratio"] == 0.2 and len(grid.provenance["scene_sha256"]) == 64
    # the rail's blocked move is in the graph: (0, 0) facing +x cannot go forward
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 0))[0]
    assert grid.next_state[s, 0] == -1


def _free(grid):
    free = np.zeros(grid.cell.max(axis=0) + 1, dtype=bool)
    free[grid.cell[:, 0], grid.cell[:, 1]] = True
    return free


@pytest.mark.slow
def test_same_seed_same_content(tmp_path):
    _, a = render(tmp_path, name="a.h5")
    _, b = render(tmp_path, name="b.h5")
    _, c = render(tmp_path, "--seed", 1, name="c.h5")
    ga, gb, gc = load_grid(a), load_grid(b), load_grid(c)
    np.testing.assert_array_equal(ga.rgb, gb.rgb)
    np.testing.assert_array_equal(ga.view_pose, gb.view_pose)
    assert not np.array_equal(ga.view_pose, gc.view_pose)


@pytest.mark.slow
def test_shards_and_workers_equal_a_single_run(tmp_path):
    _, whole = render(tmp_path, name="whole.h5")
    parts = []
    for i, workers in ((1, 1), (2, 2), (3, 1)):
        result, part = render(tmp_path, "--shard", f"{i}/3", "--workers", workers, "--license", "CC-BY-4.0",
                              "--author", "Ada", name=f"part{i}.h5")
        assert result.exit_code == 0, result.output
        parts.append(part)
    merged = tmp_path / "merged.h5"
    result = CliRunner().invoke(main, ["merge", *map(str, parts[::-1]), "-o", str(merged), "--title", "Room"])
    assert result.exit_code == 0, result.output
    assert validate(merged) == []
    with GridFile(merged) as f:  # the parts' card, with what merge adds
        assert (f.card.license, f.card.authors, f.card.title) == ("CC-BY-4.0", ("Ada",), "Room")
    a, b = load_grid(whole), load_grid(merged)
    for name in ("rgb", "view_pose", "valid", "next_state", "shortest_path", "pose"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    # an incomplete or mixed set of parts is refused, and nothing is written
    result = CliRunner().invoke(main, ["merge", str(parts[0]), str(parts[2]), "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 1 and "missing" in result.output
    _, other = render(tmp_path, "--shard", "2/3", "--seed", 5, name="other.h5")
    result = CliRunner().invoke(main, ["merge", str(parts[0]), str(other), str(parts[2]), "-o", str(tmp_path / "x.h5")])
    assert result.exit_code == 1 and "other options" in result.output
    assert not (tmp_path / "x.h5").exists()


def test_bad_input_leaves_no_output(tmp_path):
    bad = write_scene(tmp_path, "<mujoco><worldbody><geom type='box'</worldbody></mujoco>", "bad.xml")
    missing = write_scene(tmp_path, ROOM.replace("<worldbody>", '<asset><mesh name="m" file="gone.obj"/></asset>'
                                                  '<worldbody>'), "missing.xml")
    blocked = write_scene(tmp_path, ROOM, "room.xml")
    runner = CliRunner()
    for scene, extra, message in ((bad, [], "cannot load the scene"), (missing, [], "gone.obj"),
                                  (blocked, ["--robot-radius", "0.9"], "no free cell")):
        out = tmp_path / "out.h5"
        result = runner.invoke(main, ["render-scene", str(scene), "-o", str(out), *SMALL, *extra])
        assert result.exit_code == 1, result.output
        assert message in result.output and str(scene) in result.output and "Traceback" not in result.output
        assert not out.exists() and not list(tmp_path.glob(".out.h5.partial-*"))
    result = runner.invoke(main, ["render-scene", str(blocked), "-o", str(tmp_path / "o.h5"), "--gl", "vulkan"])
    assert result.exit_code == 2 and "vulkan" in result.output


def test_size_beyond_the_offscreen_buffer_is_raised(tmp_path):
    result, out = render(tmp_path, "--size", "160x120", "--samples", 1)  # the scene's buffer is 64x64
    assert result.exit_code == 0, result.output
    with h5py.File(out) as f:
        assert f["observations/rgb"].shape[2:4] == (120, 160)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["egl", "osmesa"])
def test_gl_backend(tmp_path, backend):
    reason = probe_gl(backend)
    if reason:
        pytest.skip(f"{backend} is not available here: {reason}")
    scene = write_scene(tmp_path)
    out = tmp_path / f"{backend}.h5"
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = subprocess.run([sys.executable, "-m", "gridnav.cli", "render-scene", str(scene), "-o", str(out),
                           "--gl", backend, *SMALL], capture_output=True, text=True, env=env)
    assert code.returncode == 0, code.stderr
    assert f"GL {backend}" in code.stdout
    assert validate(out) == []
    with h5py.File(out) as f:
        assert f["observations/rgb"][()].std() > 10


@pytest.mark.slow
def test_loading_a_scene_first_does_not_leave_mujoco_on_a_backend_that_cannot_render(tmp_path):
    """A library user who loads a scene (which imports mujoco) before rendering, with
    MUJOCO_GL unset: mujoco used to take its default (glfw, needs a display) and the render
    failed to create a GL context."""
    scene = write_scene(tmp_path)
    code = (f"from gridnav.sim.scene import load_model; load_model({str(scene)!r})\n"
            "from gridnav.sim.render_scene import RenderConfig, render_scene\n"
            f"render_scene(RenderConfig(scene={str(scene)!r}, output={str(tmp_path / 'o.h5')!r}, width=16, "
            "height=16, samples=1), progress=False)")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr[-1500:]
    assert validate(tmp_path / "o.h5") == []


BUNDLED = sorted((__import__("pathlib").Path(__file__).resolve().parents[1] / "scenes").glob("*.xml"))


def test_six_bundled_scenes():
    names = {p.stem for p in BUNDLED}
    assert {"kitchen", "living_room", "bathroom", "tiny_bathroom", "office_corridor", "common_room"} <= names


@pytest.mark.slow
@pytest.mark.parametrize("scene", BUNDLED, ids=lambda p: p.stem)
def test_bundled_scene_renders_into_a_connected_grid(tmp_path, scene):
    out = tmp_path / f"{scene.stem}.h5"
    result = CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(out), "--size", "16x16",
                                       "--samples", "1", "--no-progress"])
    assert result.exit_code == 0, result.output
    assert validate(out) == []
    grid = load_grid(out)
    cells = len(np.unique(grid.cell, axis=0))
    assert 20 <= cells <= 150
    assert (grid.shortest_path >= 0).all()  # one connected grid: every state reaches every other
    assert grid.rgb.std() > 10


@pytest.mark.slow
def test_conflicting_pyopengl_platform_is_refused(tmp_path):
    scene = write_scene(tmp_path)
    env = dict(os.environ, PYOPENGL_PLATFORM="osmesa")
    env.pop("MUJOCO_GL", None)
    code = subprocess.run([sys.executable, "-m", "gridnav.cli", "render-scene", str(scene), "-o",
                           str(tmp_path / "x.h5"), "--gl", "egl", *SMALL], capture_output=True, text=True, env=env)
    assert code.returncode == 1
    assert "PYOPENGL_PLATFORM is 'osmesa'" in code.stderr and "Traceback" not in code.stderr
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.slow
def test_includes_meshes_and_textures_resolve_relative_to_the_scene(tmp_path, monkeypatch):
    import cv2
    import trimesh

    folder = tmp_path / "scene"
    (folder / "assets").mkdir(parents=True)
    trimesh.creation.box(extents=(0.3, 0.3, 0.6)).export(folder / "assets" / "crate.obj")
    cv2.imwrite(str(folder / "assets" / "wood.png"), np.full((16, 16, 3), (40, 90, 160), np.uint8))
    (folder / "walls.xml").write_text(
        '<mujoco><worldbody>'
        '<geom type="box" pos="-0.05 0.75 0.5" size="0.05 0.85 0.5"/>'
        '<geom type="box" pos="2.05 0.75 0.5" size="0.05 0.85 0.5"/>'
        '<geom type="box" pos="1 -0.05 0.5" size="1.1 0.05 0.5"/>'
        '<geom type="box" pos="1 1.55 0.5" size="1.1 0.05 0.5"/>'
        '</worldbody></mujoco>')
    (folder / "room.xml").write_text(
        '<mujoco><compiler meshdir="assets" texturedir="assets"/>'
        '<asset><mesh name="crate" file="crate.obj"/><texture name="wood" type="2d" file="wood.png"/>'
        '<material name="wood" texture="wood"/></asset>'
        '<include file="walls.xml"/>'
        '<worldbody><light pos="1 0.75 3" dir="0 0 -1"/>'
        '<geom name="floor" type="plane" pos="1 0.75 0" size="1 0.75 0.1" material="wood"/>'
        '<geom type="mesh" mesh="crate" pos="1.25 0.75 0.3"/></worldbody></mujoco>')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    result = CliRunner().invoke(main, ["render-scene", str(folder / "room.xml"), "-o", "out.h5", *SMALL])
    assert result.exit_code == 0, result.output
    grid = load_grid(elsewhere / "out.h5")
    np.testing.assert_array_equal(_free(grid).T[::-1], [[1, 1, 1, 1], [1, 1, 0, 1], [1, 1, 1, 1]])


def test_missing_texture_is_named(tmp_path):
    scene = write_scene(tmp_path, ROOM.replace('builtin="checker"', 'file="gone.png"'), "tex.xml")
    result = CliRunner().invoke(main, ["render-scene", str(scene), "-o", str(tmp_path / "o.h5"), *SMALL])
    assert result.exit_code == 1 and "gone.png" in result.output
    assert not (tmp_path / "o.h5").exists()


def test_no_working_gl_backend_says_what_was_tried():
    code = ("import gridnav.render as r\n"
            "r.probe_gl = lambda backend: f'simulated failure of {backend}'\n"
            "r.select_gl('auto')\n")
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode != 0
    assert "tried egl: simulated failure of egl; osmesa: simulated failure of osmesa" in out.stderr
    assert "libosmesa6" in out.stderr


def test_a_missing_gl_library_reads_the_same_in_the_probe_and_the_command(monkeypatch):
    import ctypes.util

    from gridnav.sim.render import _first_error, missing_gl_library

    real = ctypes.util.find_library
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None if name == "OSMesa" else real(name))
    message = "libOSMesa is not installed (Debian: apt-get install libosmesa6)"
    assert probe_gl("osmesa") == missing_gl_library("osmesa") == message
    # where the library is there but the context fails, the first error, not the destructor's noise after it
    output = ("Traceback (most recent call last):\n  File \"x\", line 1\nOpenGL.error.NullFunctionError: Attempt to "
              "call an undefined function\nException ignored in: <function GLContext.__del__>\nTraceback (most recent "
              "call last):\nAttributeError: 'GLContext' object has no attribute '_context'\n")
    assert _first_error(output) == "OpenGL.error.NullFunctionError: Attempt to call an undefined function"
