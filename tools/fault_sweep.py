"""Run gridnav as a user would on bad input, damaged files, misuse and signals; count the promise kept.

    python tools/fault_sweep.py [--only SUBSTRING] [--verbose]

Each case runs ``python -m gridnav ...`` in a fresh folder and checks the README's promise:
exit 1 (2 for bad options; 128 + N for signal N), the last line of stderr an ``Error:``
line and the only line (no traceback, no crash; a bad option adds click's Usage and Try
lines; ``validate`` prints a line per problem on stdout and a count on stderr), every input
byte-identical afterwards, no ``.NAME.partial-PID`` temporary left (after SIGKILL: removed
by the next writer), no folder left behind by a command that refused, no line that shows the
error boundary's fallback (``unexpected ...``) or a numpy repr instead of the cause, no
child process left running, and a monotonic metrics step column after a stopped training is
resumed. The drive and noise cases share one tiny run, trained once (about 20 s).
Prints one row per case and the count of cases that break the promise.
"""

import argparse
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from conftest import make_grid  # noqa: E402  (the tests' tiny grids)

from gridnav.data.dataset import write_grid  # noqa: E402

SCENE = ROOT / "scenes" / "tiny_bathroom.xml"


def grid(folder: Path, name="g.h5", **kw) -> Path:
    path = folder / name
    write_grid(path, make_grid(**kw))
    return path


def edited(folder: Path, edit, name="e.h5") -> Path:
    path = grid(folder, name)
    with h5py.File(path, "r+") as f:
        edit(f)
    return path


def damaged(folder: Path, how: str) -> Path:
    path = grid(folder, "d.h5")
    raw = bytearray(path.read_bytes())
    with h5py.File(path, "r") as f:
        info = f["observations/rgb"].id.get_chunk_info(3)
    if how == "truncate":
        raw = raw[:len(raw) // 2] + bytes(len(raw) - len(raw) // 2)
    elif how == "zero":
        raw[info.byte_offset:info.byte_offset + info.size] = bytes(info.size)
    else:
        raw[info.byte_offset + 8:info.byte_offset + 48] = b"\x55" * 40
    path.write_bytes(bytes(raw))
    return path


def text(folder: Path, name: str, content) -> Path:
    path = folder / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def cases():
    """(name, setup(folder) -> argv, expected exit codes)."""
    yield "preview onto its input", lambda d: ["preview", grid(d), "-o", d / "g.h5"], {1}
    yield "export onto its input", lambda d: ["export", "--format", "zhu2017", grid(d), "-o", d / "g.h5"], {1}
    yield "import-zhu onto its input", lambda d: ["import-zhu", grid(d), "-o", d / "g.h5"], {1}
    yield "merge onto its input", lambda d: ["merge", grid(d), "-o", d / "g.h5"], {1}
    yield "render-scene onto its scene", lambda d: ["render-scene", shutil.copy(SCENE, d / "s.xml"), "-o", d / "s.xml"], {1}
    for how in ("truncate", "zero", "flip"):
        yield f"validate a {how}d file, then a good one", lambda d, how=how: ["validate", damaged(d, how), grid(d)], {1}
        yield f"info of a {how}d file", lambda d, how=how: ["info", damaged(d, how)], {0, 1} if how != "truncate" else {1}
        yield f"export a {how}d file", lambda d, how=how: ["export", "--format", "zhu2017", damaged(d, how), "-o",
                                                           d / "x.h5"], {0, 1} if how == "zero" else {1}
    yield "train on a state without valid views", lambda d: [
        "train", "--data", edited(d, lambda f: f["observations/valid"].__setitem__(4, False)), "--out", d / "r",
        "--steps", "100", "--image-size", "36", "--no-progress"], {1}
    yield "train on unreachable targets", lambda d: [
        "train", "--data", edited(d, lambda f: f["graph/shortest_path"].__setitem__(
            (), -1 * (1 - np.eye(28, dtype=np.int16)))), "--out", d / "r", "--steps", "100", "--image-size", "36",
        "--no-progress"], {1}
    yield "grid_step_m inf validates", lambda d: ["validate", edited(d, lambda f: f.attrs.__setitem__(
        "grid_step_m", np.inf))], {1}
    yield "render-scene --noise-ratio nan", lambda d: ["render-scene", SCENE, "-o", d / "o.h5", "--noise-ratio", "nan"], {2}
    yield "import-real --grid-step inf", lambda d: ["import-real", d, "-o", d / "o.h5", "--grid-step", "inf"], {2}
    yield "render-scene --seed -1", lambda d: ["render-scene", SCENE, "-o", d / "o.h5", "--seed", "-1"], {2}
    for key, value in (("steps", "many"), ("steps", "1e400"), ("lr", "-0.1"), ("lr", ".nan"), ("image_size", "100000"),
                       ("experts", "-1"), ("envs_per_worker", "100000"), ("workers", "1000"), ("gamma", "5"),
                       ("converged_at", "2"), ("feature_dim", "0"), ("max_steps", "true"),
                       ("stop_at_convergence", '"no"')):
        yield f"config {key}: {value}", lambda d, key=key, value=value: [
            "train", "--config", text(d, "c.yaml", f"{key}: {value}\n"), "--data", grid(d), "--out", d / "r"], {1}
    yield "config not UTF-8", lambda d: ["train", "--config", text(d, "c.yaml", b"steps: \xff\n"), "--data", grid(d),
                                         "--out", d / "r"], {1}
    for what, payload in (("a list", "[1, 2]"), ("a tensor", "torch.zeros(3)"), ("no config", "{'model': {}}"),
                          ("a Python object", "{'x': Path('.')}")):
        yield f"evaluate a checkpoint that is {what}", lambda d, payload=payload: checkpoint_case(d, payload), {1}
    yield "a zero-byte and a 100000x100000 photo", photos_case, {1}
    yield "a pose of 1e400", lambda d: photo_folder(d, ["1e400_0_0.png", "0_0_0.png"]), {1}
    yield "calibration with NaN", lambda d: calibration_case(d, "161.0, 0, 160", "nan, 0, 160"), {1}
    yield "calibration with 3 coefficients", lambda d: calibration_case(d, "0.1, -0.2, 0, 0, 0", "0.1, -0.2, 0"), {1}
    yield "calibration image_width .inf", lambda d: calibration_case(d, "image_width: 320", "image_width: .inf"), {1}
    yield "manifest not UTF-8", lambda d: ["import-real", d, "-o", d / "o.h5", "--grid-step", "0.5", "--poses",
                                           text(d, "p.csv", b"image,x,y,yaw\n\xff,0,0,0\n")], {1}
    yield "manifest field of 200 KB", lambda d: ["import-real", d, "-o", d / "o.h5", "--grid-step", "0.5", "--poses",
                                                 text(d, "p.csv", 'image,x,y,yaw\n"' + "a" * 200_000 + '",0,0,0\n')], {1}
    yield "blocked file not UTF-8", lambda d: photo_folder(d, ["0_0_0.png"], ["--blocked", text(d, "b.txt", b"\xff")]), {1}
    yield "a 100 m floor", lambda d: ["render-scene", scene_with(d, 'size="50 50 0.1"'), "-o", d / "o.h5"], {1}
    yield "gridnav_origin NaN", lambda d: ["render-scene", scene_with(
        d, numerics='<custom><numeric name="gridnav_origin" data="nan 0"/></custom>'), "-o", d / "o.h5"], {1}
    yield "data -o where NAME.h5 is a folder", lambda d: (d / "tiny_bathroom.h5").mkdir() or [
        "data", "-o", d, "--scenes", "tiny_bathroom", "--size", "8", "--samples", "1"], {1}
    yield "merge a damaged part", merge_case, {1}
    yield "sparse file preview", sparse_case, {1}
    # the sharing tools (issue 14): a bad card, an address with no server, a peer file without its keys
    yield "annotate with a malformed licence", lambda d: ["annotate", grid(d), "--license", "CC BY 4.0"], {2}
    yield "annotate with a citation that is not BibTeX", lambda d: [
        "annotate", grid(d), "--citation", text(d, "refs.bib", "@article{x, title = }")], {2}
    yield "info of a URL nobody serves", lambda d: ["info", "http://127.0.0.1:9/none.h5"], {1}
    yield "import-kulhanek of a file without their keys", lambda d: ["import-kulhanek", grid(d), "-o", d / "k.h5"], {1}
    # interiors (issue 25): meshes and scene files import-mesh refuses
    yield "import-mesh of a text file named .obj", lambda d: ["import-mesh", text(d, "x.obj", "not a mesh\n"), "-o",
                                                                d / "scene"], {1}
    yield "import-mesh of a Draco glTF", lambda d: ["import-mesh", text(d, "x.gltf", json.dumps(
        {"asset": {"version": "2.0"}, "extensionsRequired": ["KHR_draco_mesh_compression"]})), "-o", d / "scene"], {1}
    yield "import-mesh of a scene file with an unknown key", lambda d: [
        "import-mesh", text(d, "s.toml", '[stage]\nmesh = "x.glb"\nsize = 3\n'), "-o", d / "scene"], {1}
    yield "import-mesh --max-triangles 0", lambda d: ["import-mesh", text(d, "x.obj", "v 0 0 0\nf 1 1 1\n"),
                                                      "-o", d / "scene", "--max-triangles", "0"], {2}
    yield "import-mesh --classes of a file that is not TOML", lambda d: [
        "import-mesh", text(d, "x.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), "-o", d / "scene", "--classes",
        text(d, "c.toml", "[classes\n")], {1}
    yield "render-scene --randomize fog", lambda d: ["render-scene", SCENE, "-o", d / "o.h5", "--randomize", "fog"], {1}
    yield "preview --overlay class of a file without segmentation", lambda d: [
        "preview", grid(d), "-o", d / "p.png", "--overlay", "class"], {1}
    # the commands added since (issue 23): drive, experiment noise and ablation, card, and the last side files
    drive = ["drive", lambda: RUN.run, "--scene", lambda: RUN.scene, "--episodes", "2", "--drift", "0"]
    yield "drive --start 99999", lambda d: [*drive, "--start", "99999", "--out", d / "out"], {1}
    yield "drive --target 99999", lambda d: [*drive, "--target", "99999", "--out", d / "out"], {1}
    yield "drive --start 5 --target 5", lambda d: [*drive, "--start", "5", "--target", "5", "--out", d / "out"], {1}
    yield "drive --episodes 1000000000000", lambda d: [*drive, "--episodes", "1000000000000", "--out", d / "out"], {2}
    yield "drive --env-index 7", lambda d: [*drive, "--env-index", "7", "--out", d / "out"], {1}
    yield "drive an edited scene", lambda d: [
        "drive", lambda: RUN.run, "--scene", text(d, "tiny_bathroom.xml", SCENE.read_text().replace(
            "<worldbody>", "<worldbody><!-- edited -->")), "--out", d / "out"], {1}
    yield "drive a run on a grid not rendered here", lambda d: [
        "drive", lambda: RUN.foreign, "--scene", SCENE, "--env-index", "0", "--out", d / "out"], {1}
    noise = ["experiment", "noise", SCENE, "--merlin", lambda: RUN.run, "--samples", "2", "--episodes", "4"]
    for ratios in ("nan", "inf", "-1", "0,x"):
        yield f"experiment noise --ratios {ratios}", lambda d, r=ratios: [*noise, "--ratios", r, "--out", d / "o"], {2}
    yield "experiment noise on a run whose checkpoint is not one", lambda d: [
        "experiment", "noise", SCENE, "--merlin", broken_run(d), "--out", d / "o"], {1}
    yield "experiment noise with two scenes for a one-scene run", lambda d: [
        "experiment", "noise", SCENE, ROOT / "scenes" / "bathroom.xml", "--merlin", lambda: RUN.run, "--out",
        d / "o"], {1}
    yield "experiment noise on a scene the run was not trained on", lambda d: [
        "experiment", "noise", ROOT / "scenes" / "kitchen.xml", "--merlin", lambda: RUN.run, "--out", d / "o"], {1}
    yield "experiment noise --joint given a MERLIN run", lambda d: [
        "experiment", "noise", SCENE, "--joint", lambda: RUN.run, "--out", d / "o"], {1}
    ablation = ["experiment", "ablation", "--steps", "100", "--rows", "merlin", "--seeds", "1"]
    yield "experiment ablation on a file that is not HDF5", lambda d: [
        *ablation, "--data", grid(d), text(d, "n.h5", "not a grid file"), "--out", d / "o"], {1}
    yield "experiment ablation on a truncated file", lambda d: [
        *ablation, "--data", grid(d), damaged(d, "truncate"), "--out", d / "o"], {1}
    yield "experiment ablation on an unserved URL", lambda d: [
        *ablation, "--data", grid(d), "http://127.0.0.1:9/none.h5", "--out", d / "o"], {1}
    yield "experiment ablation --seeds 0", lambda d: [
        "experiment", "ablation", "--data", grid(d), grid(d, "h.h5"), "--seeds", "0", "--out", d / "o"], {2}
    yield "experiment ablation --config steps x", lambda d: [
        "experiment", "ablation", "--data", grid(d), grid(d, "h.h5"), "--config", text(d, "c.yaml", 'steps: "x"\n'),
        "--out", d / "o"], {1}
    yield "card of a file with a corrupt pose chunk", lambda d: ["card", corrupt_pose(d), "-o", d / "c" / "README.md"], {1}
    yield "card of a file with a malformed licence", lambda d: [
        "card", edited(d, lambda f: f.attrs.__setitem__("license", "CC BY 4.0")), "-o", d / "c" / "README.md"], {1}
    yield "calibration image_width 640.5", lambda d: calibration_case(d, "image_width: 320", "image_width: 640.5"), {1}
    yield "occupancy YAML resolution 1e-9", lambda d: photo_folder(d, [f"0_0_{y}.png" for y in (0, 90, 180, 270)], [
        "--occupancy", occupancy_yaml(d, "1e-9")]), {1}
    yield "--occupancy-resolution 1e-9", lambda d: photo_folder(d, ["0_0_0.png"], [
        "--occupancy", occupancy_yaml(d, "0.05").with_name("map.png"), "--occupancy-resolution", "1e-9",
        "--occupancy-origin", "0 0"]), {2}
    yield "validate a URL nobody serves", lambda d: ["validate", "http://127.0.0.1:9/none.h5"], {1}
    # the viewer (issue 28): a damaged file, a URL nobody serves, a port out of range, a bad --run (a port
    # in use: tests/test_view.py)
    yield "view a truncated file", lambda d: ["view", damaged(d, "truncate")], {1}
    yield "view a URL nobody serves", lambda d: ["view", "http://127.0.0.1:9/none.h5"], {1}
    yield "view on port 70000", lambda d: ["view", grid(d), "--port", "70000"], {2}
    yield "view --run of a folder that is no run", lambda d: (d / "norun").mkdir() or [
        "view", grid(d), "--run", d / "norun"], {1}
    yield "info of a malformed URL", lambda d: ["info", "http://[::1"], {2}


class _Run:
    """A tiny MERLIN run on the tiny bathroom, trained once for the drive and noise cases (and a
    run on a hand-made grid, which no scene rendered), in a folder of its own outside the cases'."""

    def __init__(self):
        self._folder = None

    def _make(self):
        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="fault-sweep-run-"))
            data = self._folder / "tiny_bathroom.h5"
            subprocess.run([sys.executable, "-m", "gridnav", "render-scene", SCENE, "-o", data, "--size", "36x36",
                            "--samples", "1", "--no-progress"], check=True, capture_output=True)
            for name, files in (("run", [data]), ("foreign", [grid(self._folder, size=36)])):
                subprocess.run([sys.executable, "-m", "gridnav", "train", "--data", *files, "--out",
                                self._folder / name, "--steps", "100", "--image-size", "36", "--no-progress"],
                               check=True, capture_output=True)
        return self._folder

    @property
    def run(self) -> Path:
        return self._make() / "run"

    @property
    def foreign(self) -> Path:
        return self._make() / "foreign"

    @property
    def scene(self) -> Path:
        return SCENE

    def close(self):
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)


RUN = _Run()


def broken_run(folder: Path) -> Path:
    run = folder / "broken"
    shutil.copytree(RUN.run, run)
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    return run


def corrupt_pose(folder: Path) -> Path:
    path = grid(folder, "p.h5")
    with h5py.File(path, "r") as f:
        dataset = f["observations/pose"]
        info = dataset.id.get_chunk_info(0) if dataset.chunks else None
        offset, size = (info.byte_offset, info.size) if info else (dataset.id.get_offset(), 16)
    raw = bytearray(path.read_bytes())
    raw[offset:offset + size] = b"\x55" * size
    path.write_bytes(bytes(raw))
    return path


def occupancy_yaml(folder: Path, resolution: str) -> Path:
    import cv2

    cv2.imwrite(str(folder / "map.png"), np.full((10, 10), 254, np.uint8))
    return text(folder, "map.yaml", f"image: map.png\nresolution: {resolution}\norigin: [0, 0, 0]\n")


def checkpoint_case(folder: Path, payload: str):
    run = folder / "run"
    run.mkdir()
    subprocess.run([sys.executable, "-c", f"import torch; from pathlib import Path; torch.save({payload}, "
                                          f"{str(run / 'checkpoint.pt')!r})"], check=True)
    return ["evaluate", run, "--episodes", "2"]


def photo_folder(folder: Path, names, extra=()):
    import cv2

    photos = folder / "photos"
    photos.mkdir()
    for i, name in enumerate(names):  # distinct bytes: the importer rejects duplicates
        cv2.imwrite(str(photos / name), np.full((8, 8, 3), 90 + i, np.uint8))
    return ["import-real", photos, "-o", folder / "o.h5", "--grid-step", "0.5", "--pattern", "{x}_{y}_{yaw}.png",
            *extra]


def photos_case(folder: Path):
    import struct
    import zlib

    argv = photo_folder(folder, [])
    (folder / "photos" / "0_0_0.png").write_bytes(b"")
    ihdr = b"IHDR" + struct.pack(">IIBBBBB", 100_000, 100_000, 8, 2, 0, 0, 0)
    bomb = (b"\x89PNG\r\n\x1a\n" + struct.pack(">I", 13) + ihdr + struct.pack(">I", zlib.crc32(ihdr))
            + struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND")))
    (folder / "photos" / "0_0_90.png").write_bytes(bomb)
    return argv


def calibration_case(folder: Path, old: str, new: str):
    calibration = ("image_width: 320\nimage_height: 240\ncamera_matrix: {rows: 3, cols: 3, data: [161.0, 0, 160, 0, "
                   "161.0, 120, 0, 0, 1]}\ndistortion_model: plumb_bob\ndistortion_coefficients: {rows: 1, cols: 5, "
                   "data: [0.1, -0.2, 0, 0, 0]}\n").replace(old, new)
    return photo_folder(folder, ["0_0_0.png"], ["--calibration", text(folder, "cam.yaml", calibration)])


def scene_with(folder: Path, floor: str = 'size="1 0.75 0.1"', numerics: str = ""):
    from scenes import ROOM

    return text(folder, "s.xml", ROOM.replace('size="1 0.75 0.1"', floor).replace("<worldbody>",
                                                                                  numerics + "<worldbody>"))


def merge_case(folder: Path):
    scene = scene_with(folder)
    parts = []
    for i in (1, 2):
        subprocess.run([sys.executable, "-m", "gridnav", "render-scene", scene, "-o", folder / f"p{i}.h5", "--size",
                        "16x16", "--samples", "1", "--shard", f"{i}/2", "--no-progress"], check=True,
                       capture_output=True)
        parts.append(folder / f"p{i}.h5")
    with h5py.File(parts[1], "r+") as f:
        f.attrs["header"] = "{not json"
    return ["merge", *parts, "-o", folder / "m.h5"]


def sparse_case(folder: Path):
    from gridnav.data.dataset import Camera, GridWriter

    cell = np.repeat([[0, 0], [100_000, 0]], 4, axis=0).astype(np.int32)
    rotation = np.tile(np.arange(4, dtype=np.uint8), 2)
    nxt = np.full((8, 4), -1, np.int32)
    for s in range(8):
        nxt[s, 2], nxt[s, 3] = s - s % 4 + (s + 1) % 4, s - s % 4 + (s - 1) % 4
    pose = np.column_stack([cell * 0.5, rotation * np.pi / 2]).astype(np.float32)
    with GridWriter(folder / "sp.h5", env_name="sp", source="sim", grid_step_m=0.5, cell=cell, rotation=rotation,
                    pose=pose, next_state=nxt, camera=Camera.pinhole(8, 8, 60, 0.3), num_views=1) as writer:
        writer.write_views(0, np.full((8, 1, 8, 8, 3), 9, np.uint8), pose[:, None])
    return ["preview", folder / "sp.h5", "-o", folder / "p.png"]


def snapshot(folder: Path) -> dict:
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in folder.rglob("*") if p.is_file()}


def check(folder, before, result, expected, argv, folders_before=()) -> list[str]:
    broken = []
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    if result.returncode not in expected:
        broken.append(f"exit {result.returncode}, expected {sorted(expected)}")
    if argv[0] == "validate":  # its own format: a line per problem on stdout, a count on stderr
        files = [str(a) for a in argv[1:]]
        if not all(any(line.startswith(f + ": ") for f in files) for line in result.stdout.splitlines()):
            broken.append("validate printed a line that names no file")
        if result.returncode and not (len(lines) == 1 and lines[0].endswith("files have problems")):
            broken.append(f"validate's stderr is not its count: {lines[-3:]}")
    elif result.returncode == 2:  # click's usage error: Usage and Try lines, then the Error line
        if not lines or not lines[-1].startswith("Error: ") or any(
                not line.startswith(("Usage:", "Try ")) for line in lines[:-1]):
            broken.append(f"stderr is not a usage error: {lines[-3:]}")
    elif result.returncode != 0 and (not lines or not lines[-1].startswith("Error: ") or len(lines) != 1):
        broken.append(f"stderr is not one Error: line: {lines[-3:]}")
    if "Traceback" in result.stderr + result.stdout:
        broken.append("traceback")
    if "unexpected " in result.stderr + result.stdout:
        broken.append("the boundary's fallback instead of the cause (an 'unexpected' error)")
    if "np.float" in result.stderr + result.stdout or "np.int" in result.stderr + result.stdout:
        broken.append("a value shown as numpy's repr")
    after = snapshot(folder)
    changed = [p.name for p, digest in before.items() if after.get(p) != digest]
    if changed:
        broken.append(f"inputs changed: {changed}")
    left = [p.name for p in folder.rglob(".*partial-*")]
    if left:
        broken.append(f"temporaries left: {left}")
    made = sorted(p.name for p in folders(folder) - set(folders_before))
    if result.returncode != 0 and made:
        broken.append(f"a refused command left folders behind: {made}")
    return broken


def folders(folder: Path) -> set:
    return {p for p in folder.rglob("*") if p.is_dir()}


def signal_cases():
    """(name, signal, expected exit) for render-scene --workers 2 and train, stopped mid-way."""
    for command in ("render-scene", "train"):
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            yield f"{command} stopped by {signal.Signals(signum).name}", command, signum


def run_signal_case(folder: Path, command: str, signum: int) -> list[str]:
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if command == "render-scene":
        argv = ["render-scene", ROOT / "scenes" / "kitchen.xml", "-o", folder / "k.h5", "--workers", "2", "--size",
                "128x128", "--samples", "12", "--no-progress"]
    else:
        argv = ["train", "--data", grid(folder, size=36), "--out", folder / "run", "--steps", "100000",
                "--image-size", "36", "--log-every", "200", "--checkpoint-every", "200", "--no-progress"]
    before = snapshot(folder)
    process = subprocess.Popen([sys.executable, "-m", "gridnav", *map(str, argv)], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=env, cwd=folder)
    time.sleep(8)
    children = Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=120)
    time.sleep(3)
    broken = []
    expected = -signal.SIGKILL if signum == signal.SIGKILL else 128 + signum
    if process.returncode != expected:
        broken.append(f"exit {process.returncode}, expected {expected}")
    if "Traceback" in stderr:
        broken.append("traceback")
    if "leaked" in stderr or "Warning" in stderr:
        broken.append(f"warnings after the error: {stderr.strip()[-300:]}")
    alive = [c for c in children if Path(f"/proc/{c}").exists()
             and Path(f"/proc/{c}/stat").read_text().split()[2] != "Z"]
    if alive:
        broken.append(f"{len(alive)} child processes still running")
    if signum == signal.SIGKILL and command == "render-scene":  # the next writer removes the dead one's temporary
        write_grid(folder / "k.h5", make_grid())
    if command == "train" and (folder / "run" / "checkpoint.pt").exists():  # resume, then stop it again
        resumed = subprocess.Popen([sys.executable, "-m", "gridnav", "train", "--resume", folder / "run", "--steps",
                                    "100000", "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                   text=True, env=env)
        time.sleep(8)
        resumed.send_signal(signal.SIGTERM)
        _, stderr = resumed.communicate(timeout=120)
        if resumed.returncode not in (0, 143) or "Traceback" in stderr:
            broken.append(f"the resumed run ended with {resumed.returncode}: {stderr.strip()[-200:]}")
    left = [p.name for p in folder.rglob(".*partial-*")]
    if left:
        broken.append(f"temporaries left: {left}")
    changed = [p.name for p, digest in before.items() if snapshot(folder).get(p) != digest]
    if changed:
        broken.append(f"inputs changed: {changed}")
    metrics = folder / "run" / "metrics.csv"
    if metrics.exists():
        steps = [int(line.split(",")[0]) for line in metrics.read_text().splitlines()[1:] if line]
        if steps != sorted(steps):
            broken.append("metrics step column goes backwards")
    return broken


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="Run the cases whose name contains this.")
    parser.add_argument("--verbose", action="store_true", help="Print each case's stderr.")
    args = parser.parse_args()
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    results = []
    started = time.perf_counter()
    for name, setup, expected in cases():
        if args.only not in name:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            argv = [a() if callable(a) else a for a in setup(folder)]  # callables: the shared run, made lazily
            before, folders_before = snapshot(folder), folders(folder)
            result = subprocess.run([sys.executable, "-m", "gridnav", *map(str, argv)], capture_output=True,
                                    text=True, timeout=180, env=env, cwd=folder)
            broken = check(folder, before, result, expected, argv, folders_before)
        results.append((name, broken))
        last = (result.stderr.strip().splitlines() or [""])[-1][:110]
        print(f"{'ok ' if not broken else 'BAD'} {name:<48} exit {result.returncode}  {last}")
        for problem in broken:
            print(f"      {problem}")
        if args.verbose:
            print(result.stderr)
    for name, command, signum in signal_cases():
        if args.only not in name:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            broken = run_signal_case(Path(tmp), command, signum)
        results.append((name, broken))
        print(f"{'ok ' if not broken else 'BAD'} {name:<48}")
        for problem in broken:
            print(f"      {problem}")
    RUN.close()
    bad = sum(1 for _, broken in results if broken)
    print(f"\n{len(results)} cases in {time.perf_counter() - started:.0f} s: {len(results) - bad} keep the promise, "
          f"{bad} break it")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
