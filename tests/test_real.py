"""The real-photo importer, on real indoor photos from ../shared/fixtures/real."""

import json
import shutil
import struct
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from conftest import REAL_FIXTURES

from gridnav.cli import main
from gridnav.data.dataset import load_grid
from gridnav.data.validate import validate
from gridnav.errors import GridnavError
from gridnav.real.calibration import ImageTransform, load_calibration
from gridnav.real.importer import ImportConfig, import_real

FIXTURES = REAL_FIXTURES
OFFICE = sorted((FIXTURES / "slambook_office").glob("*.png"), key=lambda p: int(p.stem))
JOINMAP = FIXTURES / "slambook_joinmap"
TURTLEBOT = FIXTURES / "turtlebot3_camerav2_320x240.yaml"

pytestmark = pytest.mark.skipif(not FIXTURES.is_dir(), reason=f"the shared real-photo fixtures are not at {FIXTURES}")

#: Two cells, four rotations each: office photo k goes to STATES[k - 1].
STATES = [((0, 0), r) for r in range(4)] + [((1, 0), r) for r in range(4)]


def run(config_or_kwargs, **kwargs):
    config = ImportConfig(**config_or_kwargs) if isinstance(config_or_kwargs, dict) else config_or_kwargs
    return import_real(config, echo=lambda *_: None)


def pattern_folder(tmp_path):
    """Office photos 1..8 as {x}_{y}_{yaw}.png, 9 and 10 as second shots in a nested folder."""
    folder = tmp_path / "photos"
    (folder / "second").mkdir(parents=True)
    for photo, ((x, y), r) in zip(OFFICE, STATES):
        shutil.copy(photo, folder / f"{x}_{y}_{r * 90}.png")
    shutil.copy(OFFICE[8], folder / "second" / "0_0_0.png")
    shutil.copy(OFFICE[9], folder / "second" / "1_0_90.png")
    return folder


def test_pattern_layout(tmp_path):
    folder = pattern_folder(tmp_path)
    out = tmp_path / "office.h5"
    report = run(dict(folder=str(folder), output=str(out), pattern="{x}_{y}_{yaw}.png", grid_step=0.5))
    assert validate(out) == []
    grid = load_grid(out)
    assert grid.source == "real" and grid.num_states == 8 and grid.num_views == 2
    assert grid.rgb.shape == (8, 2, 128, 128, 3)
    assert report["shots_per_state"] == {"1": 6, "2": 2} and report["photos_rejected"] == 0
    # view 0 of (0, 0) rotation 0 is office photo 1, centre-cropped to square and resized
    photo = cv2.cvtColor(cv2.imread(str(OFFICE[0])), cv2.COLOR_BGR2RGB)[:, 80:560]
    expected = cv2.resize(photo, (128, 128), interpolation=cv2.INTER_AREA)
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 0))[0]
    np.testing.assert_array_equal(grid.rgb[s, 0], expected)
    assert grid.valid[s].all() and grid.valid.sum() == 10
    assert np.isnan(grid.camera.intrinsics).all() and not grid.camera.undistorted
    assert json.loads((tmp_path / "office.coverage.json").read_text())["states"] == 8


def _png16(path, photo):
    cv2.imwrite(str(path), (cv2.imread(str(photo)).astype(np.uint16) * 257))


def test_bad_files_are_reported_and_the_rest_imported(tmp_path):
    folder = pattern_folder(tmp_path)
    (folder / "2_0_0.png").write_bytes(np.random.default_rng(0).bytes(5000))            # corrupt
    (folder / "2_0_90.png").write_bytes(OFFICE[0].read_bytes()[:20000])                  # truncated
    (folder / "0_0_abc.png").write_bytes(OFFICE[0].read_bytes())                         # non-numeric
    (folder / "holiday.png").write_bytes(OFFICE[1].read_bytes())                         # no match
    (folder / "second" / "1_0_0.png").write_bytes(OFFICE[4].read_bytes())                # duplicate
    cv2.imwrite(str(folder / "second" / "0_0_90.png"), cv2.imread(str(OFFICE[2]), cv2.IMREAD_GRAYSCALE))
    _png16(folder / "second" / "0_0_180.png", OFFICE[2])
    small = cv2.resize(cv2.imread(str(OFFICE[5])), (320, 240))
    cv2.imwrite(str(folder / "second" / "0_0_270.png"), small)                           # wrong size
    out = tmp_path / "office.h5"
    report = run(dict(folder=str(folder), output=str(out), pattern="{x}_{y}_{yaw}.png", grid_step=0.5))
    assert validate(out) == []
    reasons = {item["file"]: item["reason"] for item in report["rejected"]}
    assert reasons["2_0_0.png"].startswith("unreadable")
    assert reasons["2_0_90.png"].startswith("truncated PNG")
    assert reasons["0_0_abc.png"].startswith("non-numeric field yaw='abc'")
    assert reasons["holiday.png"].startswith("name not matching the pattern")
    assert reasons["second/1_0_0.png"].startswith("duplicate of 1_0_0.png")
    assert reasons["second/0_0_270.png"] == "wrong size: 320x240, expected the most common photo size 640x480"
    notes = {item["file"]: item["note"] for item in report["notes"]}
    assert notes["second/0_0_90.png"] == "grayscale PNG converted to RGB"
    assert notes["second/0_0_180.png"] == "16-bit PNG scaled to 8 bits"
    grid = load_grid(out)
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 1))[0]
    gray = grid.rgb[s, 1].astype(int)
    assert grid.valid[s, 1] and (gray[..., 0] == gray[..., 1]).all()   # the grayscale shot, as RGB
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 2))[0]
    assert np.abs(grid.rgb[s, 1].astype(int) - grid.rgb[s, 0].astype(int)).mean() < 1.0  # 16-bit = same photo
    with pytest.raises(GridnavError, match="--strict is set"):
        run(dict(folder=str(folder), output=str(tmp_path / "strict.h5"), pattern="{x}_{y}_{yaw}.png",
                 grid_step=0.5, strict=True))
    assert not (tmp_path / "strict.h5").exists()


def _exif_jpeg(image, orientation: int) -> bytes:
    """A JPEG of ``image`` with an EXIF APP1 segment holding an orientation tag."""
    data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()
    tiff = b"MM\x00*" + struct.pack(">I", 8) + struct.pack(">H", 1) + \
        struct.pack(">HHIHH", 0x0112, 3, 1, orientation, 0) + struct.pack(">I", 0)
    app1 = b"Exif\x00\x00" + tiff
    return data[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + data[2:]


def test_exif_orientation_and_truncated_jpeg(tmp_path):
    folder = tmp_path / "jpegs"
    folder.mkdir()
    for photo, ((x, y), r) in zip(OFFICE, STATES):
        cv2.imwrite(str(folder / f"{x}_{y}_{r * 90}_0.jpg"), cv2.imread(str(photo)), [cv2.IMWRITE_JPEG_QUALITY, 95])
    # a second shot of (0, 0) facing +x: the first photo stored sideways with EXIF orientation 6
    # ("turn 90 degrees clockwise to view"), and a truncated JPEG as a second shot of (1, 0)
    upright = cv2.imread(str(OFFICE[0]))
    (folder / "0_0_0_1.jpg").write_bytes(_exif_jpeg(cv2.rotate(upright, cv2.ROTATE_90_COUNTERCLOCKWISE), 6))
    (folder / "1_0_0_1.jpg").write_bytes(cv2.imencode(".jpg", upright)[1].tobytes()[:-3000])
    out = tmp_path / "jpegs.h5"
    report = run(dict(folder=str(folder), output=str(out), pattern="{x}_{y}_{yaw}_{k}.jpg", grid_step=0.5))
    assert validate(out) == []
    reasons = {item["file"]: item["reason"] for item in report["rejected"]}
    assert list(reasons) == ["1_0_0_1.jpg"] and reasons["1_0_0_1.jpg"].startswith("truncated JPEG")
    notes = {item["file"]: item["note"] for item in report["notes"]}
    assert notes == {"0_0_0_1.jpg": "turned upright by its EXIF orientation 6"}
    grid = load_grid(out)
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 0))[0]
    assert grid.valid[s].all()
    difference = np.abs(grid.rgb[s, 1].astype(int) - grid.rgb[s, 0].astype(int)).mean()
    assert difference < 3.0  # the same photo, upright, up to JPEG noise


def _heading_2d(quaternion):
    """Yaw in a z-up frame (x = world z, y = -world x) of a camera whose optical z looks forward."""
    qx, qy, qz, qw = quaternion
    forward = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
    return np.degrees(np.arctan2(-forward[0], forward[2]))


def test_manifest_layout_with_real_poses(tmp_path):
    folder = tmp_path / "photos"
    folder.mkdir()
    rng = np.random.default_rng(2)
    rows = ["image,x,y,yaw,stamp"]
    office_pose = {}
    for k, (photo, ((x, y), r)) in enumerate(zip(OFFICE, STATES)):
        shutil.copy(photo, folder / photo.name)
        pose = (x * 0.5 + rng.uniform(-0.05, 0.05), y * 0.5 + rng.uniform(-0.05, 0.05), r * 90 + rng.uniform(-8, 8))
        office_pose[photo.name] = pose
        rows.append(f"{photo.name},{pose[0]:.4f},{pose[1]:.4f},{pose[2]:.3f},{k}")
    shutil.copy(OFFICE[8], folder / OFFICE[8].name)
    rows.append(f"{OFFICE[8].name},0.26,0.26,0,8")  # 0.34 m from the nearest cell centre
    # the joinmap frames, with their real 6-DoF poses flattened to x, y, yaw: headings of 13 to
    # 38 degrees, off the 90-degree grid; only the first is within 20 degrees
    poses = np.loadtxt(JOINMAP / "pose.txt")
    for n, pose in enumerate(poses, start=1):
        name = f"joinmap_{n}.png"
        shutil.copy(JOINMAP / "color" / f"{n}.png", folder / name)
        rows.append(f"{name},{pose[2]:.4f},{-pose[0]:.4f},{_heading_2d(pose[3:]):.3f},{n}")
    rows.append("missing.png,0,0,0,99")
    rows.append("office_x.png,zero,0,0,100")
    manifest = tmp_path / "poses.csv"
    manifest.write_text("\n".join(rows) + "\n")
    out = tmp_path / "office.h5"
    report = run(dict(folder=str(folder), output=str(out), poses=str(manifest), grid_step=0.5,
                      pos_tolerance=0.25, yaw_tolerance=20))
    assert validate(out) == []
    reasons = {item["file"]: item["reason"] for item in report["rejected"]}
    assert reasons["missing.png"].startswith("listed in poses.csv line")
    assert reasons["office_x.png"].startswith("non-numeric field x='zero'")
    assert reasons[OFFICE[8].name].startswith("pose beyond tolerance: 0.339 m from cell (1, 1)")
    assert sorted(n for n in reasons if n.startswith("joinmap")) == [f"joinmap_{n}.png" for n in range(2, 6)]
    assert all("yaw" in reasons[f"joinmap_{n}.png"] for n in range(2, 6))
    assert "poses.csv: extra column 'stamp' ignored" in report["warnings"]
    grid = load_grid(out)
    assert grid.num_states == 8 and grid.num_views == 2
    # (0, 0) facing +x has two shots, ordered by pose error: the office photo first, then
    # joinmap frame 1 (0.23 m and 13 degrees off); each view keeps its actual pose
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 0))[0]
    assert grid.valid[s].all()
    x, y, yaw = office_pose[OFFICE[0].name]
    np.testing.assert_allclose(grid.view_pose[s, 0], [x, y, np.radians(yaw)], atol=1e-4)
    np.testing.assert_allclose(grid.view_pose[s, 1, :2], [poses[0, 2], -poses[0, 0]], atol=1e-4)
    np.testing.assert_allclose(grid.pose[s], [0, 0, 0])
    assert report["pose_error_m"]["max"] <= 0.25


def test_info_layout(tmp_path):
    folder = tmp_path / "collector"
    (folder / "images").mkdir(parents=True)
    lines = ["# index grid_x grid_y grid_rot odom_x odom_y odom_yaw map_x map_y map_yaw"]
    for index, (photo, ((x, y), r)) in enumerate(zip(OFFICE, STATES)):
        shutil.copy(photo, folder / "images" / f"{index}.png")
        yaw = r * np.pi / 2
        lines.append(f"{index} {x} {y} {r} {x * 0.5:.3f} {y * 0.5:.3f} {yaw:.4f} {x * 0.5 + 0.01:.3f} "
                     f"{y * 0.5:.3f} {yaw + 0.02:.4f}")
    shutil.copy(OFFICE[8], folder / "images" / "8.png")
    lines.append("8 0 0 0 0 0 0 0.03 0.0 0.0")
    lines.append("9 5 5 0 0 0 0 0 0 0")           # no image 9
    lines.append("10 one 0 0 0 0 0 0 0 0")        # non-numeric
    (folder / "info.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "collector.h5"
    report = run(dict(folder=str(folder), output=str(out), grid_step=0.5))
    assert report["layout"] == "info" and validate(out) == []
    reasons = {item["file"]: item["reason"] for item in report["rejected"]}
    assert reasons["info.txt line 11"].startswith("no image 9")
    assert reasons["info.txt line 12"].startswith("non-numeric field grid_x='one'")
    grid = load_grid(out)
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 0))[0]
    # the map pose is the shot's pose; the better one (0.01 m off) is view 0, the 0.03 m one view 1
    np.testing.assert_allclose(grid.view_pose[s, :, 0], [0.01, 0.03], atol=1e-6)


def scaled_calibration(tmp_path, scale=2.0, drop=()):
    data = yaml.safe_load(TURTLEBOT.read_text())
    data["image_width"], data["image_height"] = int(320 * scale), int(240 * scale)
    for key, columns in (("camera_matrix", 3), ("projection_matrix", 4)):
        m = np.array(data[key]["data"]).reshape(3, columns)
        m[:2, :3] *= scale
        data[key]["data"] = m.ravel().tolist()
    for key in drop:
        data.pop(key)
    path = tmp_path / f"camera_{scale:g}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_calibration_undistorts_and_sets_the_intrinsics(tmp_path):
    folder = pattern_folder(tmp_path)
    calibration = scaled_calibration(tmp_path)
    out = tmp_path / "office.h5"
    report = run(dict(folder=str(folder), output=str(out), pattern="{x}_{y}_{yaw}.png", grid_step=0.5,
                      calibration=str(calibration), width=160, height=120))
    assert validate(out) == []
    grid = load_grid(out)
    assert grid.camera.undistorted and grid.rgb.shape[2:4] == (120, 160)
    p = np.array(yaml.safe_load(calibration.read_text())["projection_matrix"]["data"]).reshape(3, 4)[:, :3]
    # 640x480 -> 160x120: no crop (same aspect), a quarter the size, pixel centres kept
    expected = p.copy()
    expected[:2] *= 0.25
    expected[:2, 2] += 0.5 * (0.25 - 1)
    np.testing.assert_allclose(grid.camera.intrinsics, expected, rtol=1e-9)
    assert grid.camera.fovy_deg == pytest.approx(np.degrees(2 * np.arctan(60 / expected[1, 1])))
    # undistortion changes the pixels: not a plain resize of the photo
    plain = cv2.resize(cv2.cvtColor(cv2.imread(str(OFFICE[0])), cv2.COLOR_BGR2RGB), (160, 120),
                       interpolation=cv2.INTER_AREA)
    s = np.flatnonzero((grid.cell == [0, 0]).all(1) & (grid.rotation == 0))[0]
    assert np.abs(grid.rgb[s, 0].astype(int) - plain.astype(int)).mean() > 10
    assert report["warnings"] == []


def test_calibration_variants_and_mismatch(tmp_path):
    folder = pattern_folder(tmp_path)
    variant = scaled_calibration(tmp_path, drop=("distortion_model",))
    report = run(dict(folder=str(folder), output=str(tmp_path / "v.h5"), pattern="{x}_{y}_{yaw}.png",
                      grid_step=0.5, calibration=str(variant)))
    assert any("no distortion_model: assuming plumb_bob" in w for w in report["warnings"])
    with pytest.raises(GridnavError, match=r"calibration is for 320x240 images but .* is 640x480"):
        run(dict(folder=str(folder), output=str(tmp_path / "m.h5"), pattern="{x}_{y}_{yaw}.png", grid_step=0.5,
                 calibration=str(TURTLEBOT)))
    assert not (tmp_path / "m.h5").exists()
    real = load_calibration(TURTLEBOT)
    assert (real.width, real.height, real.distortion_model) == (320, 240, "plumb_bob")
    assert real.distortion.shape == (5,) and real.warnings == []


def test_image_transform_crops_to_the_aspect_ratio():
    transform = ImageTransform((640, 480), (100, 100))
    assert transform._crop == (80, 0, 480, 480)
    image = np.zeros((480, 640, 3), np.uint8)
    assert transform(image).shape == (100, 100, 3)


def test_missing_rotations_blocked_moves_and_occupancy(tmp_path):
    folder = pattern_folder(tmp_path)
    cv2.imwrite(str(folder / "2_0_0.png"), cv2.flip(cv2.imread(str(OFFICE[0])), 1))  # one rotation only
    out = tmp_path / "office.h5"
    report = run(dict(folder=str(folder), output=str(out), pattern="{x}_{y}_{yaw}.png", grid_step=0.5))
    assert report["missing_rotations"] == [{"cell": [2, 0], "rotations": [1, 2, 3]}]
    assert report["cells"] == 2
    with pytest.raises(GridnavError, match="lack rotations"):
        run(dict(folder=str(folder), output=str(tmp_path / "r.h5"), pattern="{x}_{y}_{yaw}.png", grid_step=0.5,
                 require_all_rotations=True))
    assert not (tmp_path / "r.h5").exists()
    (folder / "2_0_0.png").unlink()
    # the two cells are joined unless a wall is listed, or drawn on an occupancy map
    grid = load_grid(out)
    assert (grid.next_state[:, 0] >= 0).sum() == 2
    blocked = tmp_path / "blocked.txt"
    blocked.write_text("# wall\n0 0 1 0\n")
    run(dict(folder=str(folder), output=str(tmp_path / "b.h5"), pattern="{x}_{y}_{yaw}.png", grid_step=0.5,
             blocked=str(blocked)))
    assert load_grid(tmp_path / "b.h5").num_states == 4  # the wall splits them; one cell is kept
    raster = np.full((20, 40), 255, np.uint8)
    raster[:, 19:21] = 0   # a wall at x = 0.19 .. 0.21 m, between the cell centres 0 and 0.5
    cv2.imwrite(str(tmp_path / "map.pgm"), raster)
    (tmp_path / "map.yaml").write_text("image: map.pgm\nresolution: 0.01\norigin: [0.0, -0.1, 0.0]\n"
                                       "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    run(dict(folder=str(folder), output=str(tmp_path / "o.h5"), pattern="{x}_{y}_{yaw}.png", grid_step=0.5,
             occupancy=str(tmp_path / "map.yaml")))
    with h5py.File(tmp_path / "o.h5") as f:
        assert f["map/occupancy"].shape == (20, 40) and f["map/occupancy"].attrs["resolution"] == 0.01
    assert load_grid(tmp_path / "o.h5").num_states == 4


def test_nothing_is_written_without_a_valid_state(tmp_path):
    folder = tmp_path / "photos"
    folder.mkdir()
    shutil.copy(OFFICE[0], folder / "0_0_0.png")
    out = tmp_path / "none.h5"
    with pytest.raises(GridnavError, match="no valid state remains"):
        run(dict(folder=str(folder), output=str(out), pattern="{x}_{y}_{yaw}.png", grid_step=0.5))
    assert not out.exists()
    report = json.loads((tmp_path / "none.coverage.json").read_text())
    assert report["missing_rotations"] == [{"cell": [0, 0], "rotations": [1, 2, 3]}]


def test_cli_import_info_preview(tmp_path):
    folder = pattern_folder(tmp_path)
    out = tmp_path / "office.h5"
    runner = CliRunner()
    result = runner.invoke(main, ["import-real", str(folder), "-o", str(out), "--grid-step", "0.5",
                                  "--pattern", "{x}_{y}_{yaw}.png", "--size", "64x48", "--license", "CC-BY-4.0"])
    assert result.exit_code == 0, result.output
    assert "8 states (2 cells), 10 photos, 0 rejected" in result.output
    result = runner.invoke(main, ["info", str(out)])
    assert result.exit_code == 0 and "photos (real)" in result.output and "64x48" in result.output
    assert "CC-BY-4.0" in result.output  # the dataset card given to the importer
    result = runner.invoke(main, ["preview", str(out), "-o", str(tmp_path / "p.png")])
    assert result.exit_code == 0 and cv2.imread(str(tmp_path / "p.png")) is not None
    result = runner.invoke(main, ["import-real", str(folder), "-o", str(tmp_path / "x.h5"), "--grid-step", "0.5"])
    assert result.exit_code == 1 and "cannot tell the layout" in result.output
    result = runner.invoke(main, ["import-real", "--help"])
    assert result.exit_code == 0 and "--pattern" in result.output


def test_pattern_in_metres_and_rotation_indices(tmp_path):
    folder = tmp_path / "metres"
    folder.mkdir()
    for photo, ((x, y), r) in zip(OFFICE, STATES):
        shutil.copy(photo, folder / f"pose_{x * 0.5 + 0.02:.2f}_{y * 0.5 - 0.01:.2f}_{r}.png")
    shutil.copy(OFFICE[8], folder / "pose_0.30_0.00_0.png")   # 0.2 m from both cell centres
    out = tmp_path / "metres.h5"
    report = run(dict(folder=str(folder), output=str(out), pattern="pose_{x}_{y}_{yaw}.png", units="m",
                      yaw_units="index", grid_step=0.5, pos_tolerance=0.1))
    assert validate(out) == []
    assert [r["file"] for r in report["rejected"]] == ["pose_0.30_0.00_0.png"]
    assert report["pose_error_m"]["max"] == pytest.approx(np.hypot(0.02, 0.01), abs=1e-6)
    grid = load_grid(out)
    assert grid.num_states == 8
    np.testing.assert_allclose(grid.view_pose[:, 0, :2] - grid.pose[:, :2], [[0.02, -0.01]] * 8, atol=1e-6)


def _shot(cell, rotation, error_m=0.0, order=0, name=None):
    from gridnav.real.importer import Shot

    return Shot(Path(name or f"{cell}_{rotation}_{order}.png"), name or f"{cell}_{rotation}_{order}.png", cell,
                rotation, (0.0, 0.0, 0.0), error_m=error_m, order=order)


def test_only_cells_photographed_at_all_four_rotations_become_states():
    from gridnav.real.importer import photographed_states

    kept = [_shot((0, 0), r) for r in range(4)] + [_shot((1, 0), r) for r in (0, 2)] + [_shot((0, 0), 1, order=1)]
    by_state, missing, complete = photographed_states(kept)
    assert complete == [(0, 0)] and missing == {(1, 0): [1, 3]}
    assert by_state[((0, 0), 1)] == [1, 6] and by_state[((1, 0), 2)] == [5]


def test_a_states_views_are_its_shots_best_pose_first_then_input_order():
    from gridnav.data.grid import build_grid
    from gridnav.real.importer import photographed_states, view_order

    kept = [_shot((5, 7), r) for r in range(4)]
    kept += [_shot((5, 7), 0, error_m=0.2, order=1), _shot((5, 7), 0, error_m=0.0, order=2)]
    by_state, _, complete = photographed_states(kept)
    graph = build_grid(np.ones((1, 1), dtype=bool))
    order = view_order(graph, by_state, kept, np.array(complete[0]), step=0.5)
    first = int(np.flatnonzero(graph.rotation == 0)[0])
    assert order[first] == [0, 5, 4]  # error 0 (input order 0, then 2), then error 0.2 m
    assert sorted(len(o) for o in order) == [1, 1, 1, 3]
