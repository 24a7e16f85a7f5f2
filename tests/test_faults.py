"""Bad input, damaged files and misuse, family by family: one ``Error:`` line naming the file
or option, exit 1 (2 for options), no traceback, nothing written."""

import json
import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import torch
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.dataset import Camera, GridWriter, Noise, write_grid
from gridnav.data.validate import validate
from gridnav.errors import GridnavError
from gridnav.real.calibration import load_calibration
from gridnav.real.importer import ImportConfig, decode, import_real, read_blocked, read_occupancy
from gridnav.sim.scene import scene_grid
from merlin.checkpoint import CHECKPOINT
from merlin.config import TrainConfig, config_from_dict, read_config_file
from merlin.trainer import RunLock, train
from scenes import ROOM, write_scene

FIXTURES = Path(__file__).resolve().parents[1] / "../shared/fixtures/real"
OFFICE = sorted((FIXTURES / "slambook_office").glob("*.png"), key=lambda p: int(p.stem))
needs_photos = pytest.mark.skipif(not FIXTURES.is_dir(), reason=f"the shared real-photo fixtures are not at {FIXTURES}")


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(result, code=1) -> str:
    assert result.exit_code == code, result.output
    lines = result.output.strip().splitlines()
    assert lines[-1].startswith("Error: ") and "Traceback" not in result.output, result.output
    return lines[-1]


def partials(folder) -> list[str]:
    return sorted(p.name for p in Path(folder).rglob(".*partial-*"))


# ---------------------------------------------------------------- damaged grid files

def _chunk(path, name, state):
    with h5py.File(path, "r") as f:
        info = f[name].id.get_chunk_info(state)
    return info.byte_offset, info.size


def _damage(path, offset, data):
    raw = bytearray(path.read_bytes())
    raw[offset:offset + len(data)] = data
    path.write_bytes(bytes(raw))


@pytest.fixture
def damaged(grid_file, tmp_path):
    """name -> a copy of the grid file damaged one way."""
    files = {}
    data = grid_file.read_bytes()
    files["truncated and zero-padded"] = tmp_path / "truncated.h5"
    files["truncated and zero-padded"].write_bytes(data[:len(data) // 2] + bytes(len(data) - len(data) // 2))
    for name, dataset, fill in (("a chunk's bytes changed", "observations/rgb", b"\x55" * 40),
                                ("a compressed chunk changed", "graph/shortest_path", b"\x55" * 20)):
        files[name] = tmp_path / f"{dataset.replace('/', '_')}.h5"
        shutil.copy(grid_file, files[name])
        offset, _ = _chunk(files[name], dataset, 3 if dataset == "observations/rgb" else 0)
        _damage(files[name], offset + 4, fill)
    files["a whole chunk zeroed"] = tmp_path / "zeroed.h5"
    shutil.copy(grid_file, files["a whole chunk zeroed"])
    offset, size = _chunk(files["a whole chunk zeroed"], "observations/rgb", 5)
    _damage(files["a whole chunk zeroed"], offset, bytes(size))  # its Fletcher-32 zeroed with it
    return files


@pytest.mark.parametrize("kind", ["truncated and zero-padded", "a chunk's bytes changed",
                                  "a compressed chunk changed", "a whole chunk zeroed"])
def test_validate_finds_damaged_bytes_and_goes_on_with_the_next_file(damaged, grid_file, kind):
    result = run("validate", damaged[kind], grid_file)
    assert result.exit_code == 1
    assert f"{damaged[kind]}: " in result.output and "valid" not in result.output.split(str(damaged[kind]))[1][:8]
    assert f"{grid_file}: valid" in result.output


@pytest.mark.parametrize("command", [["info", "{f}"], ["preview", "{f}", "-o", "{d}/p.png"],
                                     ["export", "--format", "zhu2017", "{f}", "-o", "{d}/e.h5"]])
def test_readers_name_a_truncated_file(damaged, tmp_path, command):
    path = damaged["truncated and zero-padded"]
    line = one_error_line(run(*[a.format(f=path, d=tmp_path) for a in command]))
    assert str(path) in line and "truncated or corrupt" in line
    assert not (tmp_path / "p.png").exists() and not (tmp_path / "e.h5").exists() and partials(tmp_path) == []


def test_export_names_an_unreadable_chunk(damaged, tmp_path):
    path = damaged["a compressed chunk changed"]
    line = one_error_line(run("export", "--format", "zhu2017", path, "-o", tmp_path / "e.h5"))
    assert str(path) in line and "cannot be read" in line and partials(tmp_path) == []


def _edited(grid_file, tmp_path, name, edit):
    path = tmp_path / name
    shutil.copy(grid_file, path)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def test_train_names_a_file_whose_content_would_crash_it(grid_file, tmp_path):
    def no_views(f):
        valid = f["observations/valid"][()]
        valid[4] = False
        f["observations/valid"][...] = valid

    def no_paths(f):
        f["graph/shortest_path"][...] = -1 * (1 - np.eye(len(f["states/cell"]), dtype=np.int16))

    for name, edit, message in (("views.h5", no_views, "no valid view"), ("paths.h5", no_paths, "no state can reach")):
        path = _edited(grid_file, tmp_path, name, edit)
        line = one_error_line(run("train", "--data", path, "--out", tmp_path / name.replace(".h5", ""),
                                  "--steps", "100", "--image-size", "36", "--no-progress"))
        assert str(path) in line and message in line, line
        assert not (tmp_path / name.replace(".h5", "")).exists()  # refused before anything was written


@pytest.mark.slow
def test_gridnav_data_renders_a_damaged_file_again(tmp_path):
    options = ["data", "-o", tmp_path, "--scenes", "tiny_bathroom", "--size", "16", "--samples", "1", "--workers", "1"]
    assert run(*options).exit_code == 0
    path = tmp_path / "tiny_bathroom.h5"
    offset, _size = _chunk(path, "observations/rgb", 2)
    _damage(path, offset + 2, b"\x00\xff" * 8)
    result = run(*options)
    assert result.exit_code == 0 and "does not validate" in result.output and validate(path) == []
    assert "up to date" in run(*options).output


def test_a_locked_file_is_called_locked(grid_file):
    holder = subprocess.Popen([sys.executable, "-c", f"import h5py, time; f = h5py.File({str(grid_file)!r}, 'a'); "
                                                     f"print('open', flush=True); time.sleep(30)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        result = run("info", grid_file)
        if result.exit_code == 0:
            pytest.skip("HDF5 file locking is off here")
        assert "locked by another process" in one_error_line(result)
    finally:
        holder.kill()
        holder.wait()


# ---------------------------------------------------------------- values writers refuse and the validator catches

def test_the_validator_refuses_non_finite_values(grid_file, tmp_path):
    for name, edit, message in (
            ("step.h5", lambda f: f.attrs.__setitem__("grid_step_m", np.inf), "grid_step_m"),
            ("noise.h5", lambda f: f["noise"].attrs.__setitem__("ratio", np.nan), "noise ratio")):
        problems = validate(_edited(grid_file, tmp_path, name, edit))
        assert len(problems) == 1 and message in problems[0], problems


def test_writers_refuse_what_the_validator_would_reject(tmp_path):
    grid = make_grid()
    base = dict(env_name="x", source="sim", grid_step_m=0.5, cell=grid.cell, rotation=grid.rotation, pose=grid.pose,
                next_state=grid.next_state, camera=grid.camera, num_views=2)
    for change, message in ((dict(grid_step_m=float("inf")), "grid_step_m"),
                            (dict(noise=Noise("gaussian", float("nan"))), "noise ratio"),
                            (dict(next_state=np.where(grid.next_state == 3, 999, grid.next_state)), "next_state")):
        with pytest.raises(GridnavError, match=message):
            GridWriter(tmp_path / "x.h5", **(base | change))
    views = np.zeros((grid.num_states, 2, 8, 8, 3), np.uint8)
    pose = grid.view_pose.copy()
    pose[3, 1] = np.nan
    with pytest.raises(GridnavError, match="not finite"):
        with GridWriter(tmp_path / "x.h5", **base) as writer:
            writer.write_views(0, views, pose)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("args", [["render-scene", "{scene}", "-o", "{d}/o.h5", "--noise-ratio", "nan"],
                                  ["render-scene", "{scene}", "-o", "{d}/o.h5", "--grid-step", "inf"],
                                  ["import-real", "{d}", "-o", "{d}/o.h5", "--grid-step", "inf"],
                                  ["render-scene", "{scene}", "-o", "{d}/o.h5", "--seed", "-1"],
                                  ["train", "--data", "{scene}", "--out", "{d}/r", "--seed", "99999999999"]])
def test_options_refuse_non_finite_and_out_of_range_values(tmp_path, args):
    scene = write_scene(tmp_path)
    result = run(*[a.format(scene=scene, d=tmp_path) for a in args])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert not (tmp_path / "o.h5").exists()


def test_a_sparse_file_is_refused_by_preview_instead_of_allocating_terabytes(tmp_path):
    cell = np.repeat([[0, 0], [100_000, 0]], 4, axis=0).astype(np.int32)
    rotation = np.tile(np.arange(4, dtype=np.uint8), 2)
    next_state = np.full((8, 4), -1, np.int32)
    for s in range(8):
        base = s - s % 4
        next_state[s, 2], next_state[s, 3] = base + (s + 1) % 4, base + (s - 1) % 4
    pose = np.column_stack([cell * 0.5, rotation * np.pi / 2]).astype(np.float32)
    path = tmp_path / "sparse.h5"
    with GridWriter(path, env_name="sparse", source="sim", grid_step_m=0.5, cell=cell, rotation=rotation, pose=pose,
                    next_state=next_state, camera=Camera.pinhole(8, 8, 60, 0.3), num_views=1) as writer:
        writer.write_views(0, np.full((8, 1, 8, 8, 3), 9, np.uint8), pose[:, None])
    assert validate(path) == []
    started = time.perf_counter()
    line = one_error_line(run("preview", path, "-o", tmp_path / "p.png"))
    assert "span 100001 x 1 grid cells" in line and time.perf_counter() - started < 10


# ---------------------------------------------------------------- training configurations and checkpoints

@pytest.mark.parametrize("values, message", [
    ({"steps": "many"}, "steps must be a whole number"), ({"steps": 1.5}, "steps"), ({"steps": 1e400}, "steps"),
    ({"lr": "fast"}, "lr must be a number"), ({"lr": -0.1}, "lr"), ({"lr": float("nan")}, "lr"),
    ({"image_size": 10}, "image_size"), ({"image_size": 100000}, "image_size"), ({"experts": -1}, "experts"),
    ({"envs_per_worker": 100000}, "envs_per_worker"), ({"workers": 1000}, "workers"), ({"gamma": 5}, "gamma"),
    ({"converged_at": 2}, "converged_at"), ({"feature_dim": 0}, "feature_dim"), ({"max_steps": True}, "max_steps"),
    ({"stop_at_convergence": "no"}, "stop_at_convergence"), ({"targets": [[1, "a"]]}, "targets"),
    ({"model": "gpt"}, "model must be one of"), ({"data": "a.h5"}, "data must be a list"),
])
def test_every_config_value_is_checked_for_type_and_range(values, message):
    with pytest.raises(GridnavError, match=f"^cfg.yaml: {message}"):
        config_from_dict(values, "cfg.yaml")


def test_whole_floats_are_taken_as_counts():
    assert config_from_dict({"steps": 1e6}, "cfg").steps == 1_000_000


def test_a_config_file_that_is_not_utf8_is_named(tmp_path, grid_file):
    path = tmp_path / "cfg.yaml"
    path.write_bytes(b"steps: 100\nmodel: \xff\xfe\n")
    with pytest.raises(GridnavError, match="not UTF-8"):
        read_config_file(path)
    path.write_text("steps: 1.5e3\n")  # YAML 1.1 reads this as a string
    line = one_error_line(run("train", "--config", path, "--data", grid_file, "--out", tmp_path / "r"))
    assert "cfg.yaml: steps must be a whole number" in line and not (tmp_path / "r").exists()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A finished tiny zhu2017 run and its grid file."""
    folder = tmp_path_factory.mktemp("trained")
    data = folder / "corridor.h5"
    write_grid(data, make_grid(np.ones((3, 1), bool), views=1, size=36, name="corridor"))
    run_folder = folder / "run"
    train(TrainConfig(data=[str(data)], model="zhu2017", steps=400, workers=1, envs_per_worker=2, image_size=36,
                      feature_dim=16, log_every=200, pretrain_samples=0), run_folder, progress=False,
          echo=lambda *_: None)
    return run_folder, data


class Payload:
    """Not a tensor: a pickle of this runs code in an unrestricted unpickler."""


def _bad_checkpoints(saved):
    model, optimizer = saved["model"], saved["optimizer"]
    return {
        "a list": [1, 2],
        "a tensor": torch.zeros(3),
        "no config": {k: v for k, v in saved.items() if k != "config"},
        "a step that is text": saved | {"step": "x"},
        "missing model keys": saved | {"model": dict(list(model.items())[:2])},
        "a model of another size": saved | {"model": {k: torch.zeros(2, *v.shape) for k, v in model.items()}},
        "no history": {k: v for k, v in saved.items() if k != "history"},
        "an empty optimiser state": saved | {"optimizer": optimizer | {"state": {}}},
        "a Python object": saved | {"extra": Payload()},
    }


@pytest.mark.parametrize("kind", ["a list", "a tensor", "no config", "a step that is text", "missing model keys",
                                  "a model of another size", "no history", "an empty optimiser state",
                                  "a Python object"])
@pytest.mark.slow
def test_checkpoints_are_checked_before_use(trained, tmp_path, kind):
    source, _data = trained
    saved = torch.load(source / CHECKPOINT, weights_only=True)
    run_folder = tmp_path / "run"
    shutil.copytree(source, run_folder)
    torch.save(_bad_checkpoints(saved)[kind], run_folder / CHECKPOINT)
    commands = [["train", "--resume", run_folder, "--steps", "800"]]
    if kind != "an empty optimiser state":  # evaluation needs no optimiser
        commands.append(["evaluate", run_folder, "--episodes", "2"])
    for args in commands:
        line = one_error_line(run(*args))
        assert str(run_folder / CHECKPOINT) in line, line
        assert "weights_only" not in line and "Re-running" not in line
        if kind == "a Python object":
            assert "not a gridnav checkpoint" in line and "Python objects" in line


@pytest.mark.slow
def test_resume_refuses_other_environments(trained, tmp_path):
    source, data = trained
    run_folder = tmp_path / "run"
    shutil.copytree(source, run_folder)
    line = one_error_line(run("train", "--resume", run_folder, "--data", data, "--data", data, "--steps", "800"))
    assert "trained on 1 environments but 2" in line


@pytest.mark.slow
def test_a_resumed_run_drops_metrics_rows_its_checkpoint_does_not_hold(trained, tmp_path):
    source, _ = trained
    run_folder = tmp_path / "run"
    shutil.copytree(source, run_folder)
    step = torch.load(run_folder / CHECKPOINT, weights_only=True)["step"]
    metrics = run_folder / "metrics.csv"
    rows = metrics.read_text().splitlines()
    # what a kill during the checkpoint's save leaves: rows logged after the step it holds
    metrics.write_text("\n".join(rows + [rows[-1].replace(f"{step},", f"{step + 500},", 1)]) + "\n")
    assert run("train", "--resume", run_folder, "--steps", str(step + 400), "--no-progress").exit_code == 0
    steps = [int(line.split(",")[0]) for line in metrics.read_text().splitlines()[1:]]
    assert steps == sorted(steps) and step + 500 not in steps


@pytest.mark.slow
def test_a_run_folder_is_locked_while_a_training_writes_it(trained, tmp_path):
    _source, data = trained
    folder = tmp_path / "busy"
    folder.mkdir()
    with RunLock(folder):
        line = one_error_line(run("train", "--data", data, "--out", folder, "--steps", "100", "--image-size", "36"))
        assert "a training is already writing this run folder" in line and f"process {os.getpid()}" in line
    assert not (folder / CHECKPOINT).exists()


# ---------------------------------------------------------------- photos and side files

def _png_header(width, height) -> bytes:
    """A PNG whose header declares ``width`` x ``height`` (IHDR, then IEND): what a decompression bomb shows."""
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))


def test_photos_that_lie_about_their_size_are_rejected_before_decoding(tmp_path):
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(_png_header(100_000, 100_000))
    assert decode(empty)[3] == "empty file (0 bytes)"
    assert "declares 100000x100000 pixels" in decode(bomb)[3]


@needs_photos
def test_a_huge_photo_that_sorts_first_does_not_become_the_reference_size(tmp_path):
    folder = tmp_path / "photos"
    folder.mkdir()
    for k, photo in enumerate(OFFICE[:8]):
        shutil.copy(photo, folder / f"{k // 4 + 1}_0_{k % 4 * 90}.png")
    (folder / "0_0_0.png").write_bytes(_png_header(20_000, 20_000))
    report = import_real(ImportConfig(folder=str(folder), output=str(tmp_path / "o.h5"), pattern="{x}_{y}_{yaw}.png",
                                      grid_step=0.5), echo=lambda *_: None)
    reasons = {r["file"]: r["reason"] for r in report["rejected"]}
    assert list(reasons) == ["0_0_0.png"] and "declares 20000x20000" in reasons["0_0_0.png"]
    assert report["photos_used"] == 8


@needs_photos
@pytest.mark.parametrize("damage", ["truncated and re-terminated", "3 KB zeroed"])
def test_corrupt_jpegs_are_rejected_even_when_libjpeg_would_decode_them(tmp_path, damage):
    data = cv2.imencode(".jpg", cv2.imread(str(OFFICE[0])), [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
    middle = len(data) // 2
    data = data[:middle] + b"\xff\xd9" if damage.startswith("truncated") else \
        data[:middle] + bytes(3000) + data[middle + 3000:]
    path = tmp_path / "x.jpg"
    path.write_bytes(data)
    assert cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) is not None  # OpenCV takes it
    assert decode(path)[3].startswith("corrupt JPEG")


@pytest.mark.parametrize("name, message", [("1e400_0_0.png", "out of range"), ("0_0_nan.png", "non-numeric")])
def test_pose_fields_that_are_not_finite_numbers_are_rejected(tmp_path, name, message):
    folder = tmp_path / "photos"
    folder.mkdir()
    cv2.imwrite(str(folder / name), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(GridnavError, match="no valid state remains"):
        import_real(ImportConfig(folder=str(folder), output=str(tmp_path / "o.h5"), pattern="{x}_{y}_{yaw}.png",
                                 grid_step=0.5), echo=lambda *_: None)
    report = json.loads((tmp_path / "o.coverage.json").read_text())
    assert message in report["rejected"][0]["reason"]


def test_cells_far_apart_are_refused_before_decoding(tmp_path):
    folder = tmp_path / "photos"
    folder.mkdir()
    for x in (0, 10_000_000):
        for r in range(4):
            cv2.imwrite(str(folder / f"{x}_{x}_{r * 90}.png"), np.full((4, 4, 3), r, np.uint8))
    line = one_error_line(run("import-real", folder, "-o", tmp_path / "o.h5", "--grid-step", "0.5",
                              "--pattern", "{x}_{y}_{yaw}.png"))
    assert "span 10000001 x 10000001 grid cells" in line and "--max-cells" in line


CALIBRATION = """image_width: 320
image_height: 240
camera_matrix: {rows: 3, cols: 3, data: [161.0, 0, 160, 0, 161.0, 120, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0.1, -0.2, 0, 0, 0]}
"""


@pytest.mark.parametrize("change, message", [
    (("161.0, 0, 160", "nan, 0, 160"), "not finite"),
    (("[0.1, -0.2, 0, 0, 0]", "[0.1, -0.2, 0]"), "takes 4 or 5 or 8 or 12 or 14 distortion coefficients"),
    (("image_width: 320", "image_width: .inf"), "image_width and image_height must be whole numbers"),
    (("image_width: 320", "image_width: 640.5"), "must be whole numbers of pixels, got 640.5 and 240"),
    (("image_height: 240", "image_height: '240'"), "got 320 and '240'"),
    (("161.0, 0, 160, 0, 161.0", "-161.0, 0, 160, 0, 161.0"), "positive focal lengths"),
])
def test_calibrations_are_checked(tmp_path, change, message):
    path = tmp_path / "camera.yaml"
    path.write_text(CALIBRATION.replace(*change))
    with pytest.raises(GridnavError, match=message):
        load_calibration(path)


def test_side_files_that_are_not_utf8_or_not_csv_are_named(tmp_path):
    for name, reader in (("camera.yaml", load_calibration), ("blocked.txt", read_blocked)):
        path = tmp_path / name
        path.write_bytes(b"0 0 1 0\n\xff\xfe\n")
        with pytest.raises(GridnavError, match=f"{name}: the .* not UTF-8"):
            reader(path)
    folder = tmp_path / "photos"
    folder.mkdir()
    manifest = tmp_path / "poses.csv"
    import csv

    limit = csv.field_size_limit()  # process-wide: the importer's tighter limit must not leak
    for content, message in ((b"image,x,y,yaw\n\xff.png,0,0,0\n", "not UTF-8"),
                             (b'image,x,y,yaw\n"' + b"a" * 200_000 + b'",0,0,0\n', "not valid CSV")):
        manifest.write_bytes(content)
        line = one_error_line(run("import-real", folder, "-o", tmp_path / "o.h5", "--grid-step", "0.5",
                                  "--poses", manifest))
        assert "poses.csv" in line and message in line
    assert csv.field_size_limit() == limit
    (folder / "images").mkdir()
    (folder / "info.txt").write_bytes(b"0 0 0 0 0 0 0 0 0 0\n\xff\n")
    assert "info.txt" in one_error_line(run("import-real", folder, "-o", tmp_path / "o.h5", "--grid-step", "0.5"))


@pytest.mark.parametrize("resolution, origin, message", [
    ("0", "[0, 0, 0]", "resolution must be a finite number"), (".nan", "[0, 0, 0]", "resolution"),
    ("-0.05", "[0, 0, 0]", "resolution"), ("0.05", "[0]", "fewer than two numbers"),
    ("0.05", "[.nan, 0, 0]", "origin must be two finite numbers"),
    ("1e-9", "[0, 0, 0]", "1e-09 m per pixel is outside 0.0001..10 m"), ("50", "[0, 0, 0]", "outside"),
])
def test_occupancy_maps_are_checked(tmp_path, resolution, origin, message):
    cv2.imwrite(str(tmp_path / "map.png"), np.full((10, 10), 254, np.uint8))
    path = tmp_path / "map.yaml"
    path.write_text(f"image: map.png\nresolution: {resolution}\norigin: {origin}\n")
    with pytest.raises(GridnavError, match=message):
        read_occupancy(ImportConfig(folder=str(tmp_path), output="o.h5", occupancy=str(path)))


def test_a_tiny_occupancy_resolution_does_not_exhaust_memory(tmp_path):
    from gridnav.real.importer import occupancy_walls

    raster = np.full((20, 20), 255, np.uint8)
    walls = occupancy_walls(np.ones((2, 2), bool), (0.0, 0.0), 0.5, raster, (-1e-9, -1e-9), 1e-9)
    assert walls.shape == (0, 4)


# ---------------------------------------------------------------- scenes

def _room(tmp_path, floor="1 0.75 0.1", numerics=""):
    text = ROOM.replace('size="1 0.75 0.1"', f'size="{floor}"').replace("<worldbody>", f"{numerics}<worldbody>")
    return write_scene(tmp_path, text, "scene.xml")


@pytest.mark.parametrize("floor, numerics, message", [
    ("50 50 0.1", "", "holds up to 200 x 200 cells, 160000 states"),
    ("1 0.75 0.1", '<custom><numeric name="gridnav_grid_step" data="0.0001"/></custom>', "--max-states"),
    ("1 0.75 0.1", '<custom><numeric name="gridnav_origin" data="nan 0"/></custom>', "gridnav_origin must be two "
                                                                                     "finite numbers"),
])
def test_scene_grids_are_bounded_before_planning(tmp_path, monkeypatch, floor, numerics, message):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning about NaN to MUJOCO_LOG.TXT here
    scene = _room(tmp_path, floor, numerics)
    started = time.perf_counter()
    with pytest.raises(GridnavError, match=message):
        scene_grid(scene)
    assert time.perf_counter() - started < 5


@pytest.mark.slow
def test_merge_names_a_damaged_part(tmp_path):
    scene = write_scene(tmp_path)
    parts = []
    for i in (1, 2):
        part = tmp_path / f"part{i}.h5"
        assert run("render-scene", scene, "-o", part, "--size", "16x16", "--samples", "1", "--shard", f"{i}/2",
                   "--no-progress").exit_code == 0
        parts.append(part)
    damages = {
        "no start": lambda f: f.attrs.__delitem__("start"),
        "bad header JSON": lambda f: f.attrs.__setitem__("header", "{not json"),
        "no views": lambda f: f.__delitem__("rgb"),
        "an out-of-range move": lambda f: f["header/next_state"].__setitem__((0, 0), 10_000),
    }
    for name, damage in damages.items():
        broken = tmp_path / "broken.h5"
        shutil.copy(parts[1], broken)
        with h5py.File(broken, "r+") as f:
            damage(f)
        other = tmp_path / "other.h5"
        shutil.copy(parts[0], other)
        if name == "an out-of-range move":
            with h5py.File(other, "r+") as f:
                f["header/next_state"][0, 0] = 10_000
        line = one_error_line(run("merge", other, broken, "-o", tmp_path / "m.h5"))
        assert ("broken.h5" in line or "m.h5" in line), (name, line)
        assert not (tmp_path / "m.h5").exists() and partials(tmp_path) == []


def test_a_bogus_mujoco_gl_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "bogus")
    line = one_error_line(run("render-scene", write_scene(tmp_path), "-o", tmp_path / "o.h5"))
    assert "MUJOCO_GL is 'bogus'" in line


def test_data_refuses_a_folder_where_its_file_goes(tmp_path):
    (tmp_path / "tiny_bathroom.h5").mkdir()
    line = one_error_line(run("data", "-o", tmp_path, "--scenes", "tiny_bathroom", "--size", "8", "--samples", "1"))
    assert "tiny_bathroom.h5: is not a file" in line and partials(tmp_path) == []


# ---------------------------------------------------------------- messages in a user's words

def test_messages_name_the_cause_not_the_boundarys_fallback(tmp_path, grid_file, monkeypatch):
    from gridnav.data.remote import RemoteError
    from gridnav.errors import describe

    # h5py reports a full disk as a RuntimeError whose text holds the errno
    flush = RuntimeError("Unable to flush file (file write failed: time = x, filename = '/d/.o.h5.partial-12', file "
                         "descriptor = 3, errno = 28, error message = 'No space left on device', buf = 0x1)")
    assert describe(flush).startswith("/d/o.h5: no space left on the device; free some space or write elsewhere")
    # an error gridnav foresaw, passed on by a library: its own words, once
    assert describe(RemoteError("http://h/a.h5: the connection failed")) == "http://h/a.h5: the connection failed"
    served = run("validate", "http://127.0.0.1:9/none.h5")
    assert served.exit_code == 1 and "unexpected" not in served.output, served.output
    assert served.output.startswith("http://127.0.0.1:9/none.h5: the connection failed")
    assert served.output.count("http://127.0.0.1:9/none.h5") == 1
    for command in ("info", "validate", "card"):
        args = [command, "http://[::1"] + (["-o", tmp_path / "c.md"] if command == "card" else [])
        line = one_error_line(run(*args), code=2)
        assert "not a valid URL (Invalid IPv6 URL)" in line and "unexpected" not in line, line
    # values as a user writes them, not numpy's reprs
    with h5py.File(grid_file, "r+") as f:
        f.attrs["grid_step_m"] = np.inf
    result = run("validate", grid_file)
    assert "grid_step_m is inf, expected" in result.output and "np.float64" not in result.output, result.output


def test_an_import_that_runs_out_of_memory_names_the_file(tmp_path, grid_file, monkeypatch):
    import gridnav.data.formats.kulhanek

    def exhausted(*args, **kwargs):
        raise MemoryError

    monkeypatch.setattr(gridnav.data.formats.kulhanek, "_convert", exhausted)
    line = one_error_line(run("import-kulhanek", grid_file, "-o", tmp_path / "k.h5"))
    assert f"{grid_file}: out of memory" in line and not (tmp_path / "k.h5").exists()


def test_an_import_whose_coverage_report_cannot_be_written_leaves_no_grid_file(tmp_path, monkeypatch):
    import gridnav.real.importer

    photos = tmp_path / "photos"
    photos.mkdir()
    for yaw in (0, 90, 180, 270):
        cv2.imwrite(str(photos / f"0_0_{yaw}.png"), np.full((8, 8, 3), 90 + yaw // 10, np.uint8))
    real = gridnav.real.importer._coverage

    def unwritable(*args, **kwargs):  # the report's bytes cannot be written, as on a full disk
        return {**real(*args, **kwargs), "x": object()}

    monkeypatch.setattr(gridnav.real.importer, "_coverage", unwritable)
    result = run("import-real", photos, "-o", tmp_path / "o.h5", "--grid-step", "0.5", "--pattern",
                 "{x}_{y}_{yaw}.png", "--size", "8x8")
    assert result.exit_code == 1, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["photos"] and not partials(tmp_path)
