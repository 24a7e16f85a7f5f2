"""Segmentation in grid files (schema 1.2): per-view instance and class ids with their label
table, written, read (by gridnav and by plain h5py), merged from part files, validated and
previewed. No MuJoCo here: tests/test_sim_import_mesh.py renders them from scenes."""

import json

import h5py
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.dataset import GridFile, GridWriter, load_grid, write_grid
from gridnav.data.layout import Labels
from gridnav.data.parts import PartWriter, merge_parts
from gridnav.data.validate import validate
from gridnav.errors import GridnavError

LABELS = Labels(["background", "wall_0", "wall_1", "chair_0"], [0, 1, 1, 2], ["background", "wall", "chair"])


def segmented(**options):
    """A tiny grid whose views carry label maps: the top rows background, then walls, a chair."""
    grid = make_grid(**options)
    n, k, h, w = grid.rgb.shape[:4]
    instance = np.zeros((n, k, h, w), dtype=np.uint16)
    instance[:, :, h // 4:] = 1 + (np.arange(n) % 2)[:, None, None, None]
    instance[:, :, h // 2:, : w // 2] = 3
    grid.instance, grid.classes, grid.labels = instance, LABELS.instance_class[instance], LABELS
    return grid


def test_label_maps_and_their_table_round_trip_and_read_with_plain_h5py(tmp_path):
    grid = segmented()
    path = tmp_path / "seg.h5"
    write_grid(path, grid)
    assert validate(path) == []
    with GridFile(path) as f:
        assert f.schema_version == "1.2" and f.labels == LABELS
        instance, classes = f.segmentation(5)
        assert np.array_equal(instance, grid.instance[5]) and np.array_equal(classes, grid.classes[5])
    loaded = load_grid(path)
    assert np.array_equal(loaded.instance, grid.instance) and loaded.labels == LABELS
    assert load_grid(path, segmentation=False).instance is None
    with h5py.File(path, "r") as f:  # as data/README.md reads it
        names = f["labels/class_name"].asstr()[()]
        ids = f["observations/class"][3, 0]
        assert names[ids[-1, 0]] == "chair" and names[ids[0, 0]] == "background"
        instance_class = f["labels/instance_class"][()]
        assert np.array_equal(instance_class[f["observations/instance"][3]], f["observations/class"][3])


def test_info_names_the_classes(tmp_path):
    path = tmp_path / "seg.h5"
    write_grid(path, segmented())
    shown = CliRunner().invoke(main, ["info", str(path)])
    assert "segmentation  instance and class ids: 3 instances of 2 classes (wall, chair)" in shown.output
    facts = json.loads(CliRunner().invoke(main, ["info", str(path), "--json"]).output)
    assert facts["segmentation"] == {"instances": 3, "classes": ["wall", "chair"]}


def test_a_file_without_segmentation_says_so_and_old_versions_stay_valid(tmp_path):
    path = tmp_path / "plain.h5"
    write_grid(path, make_grid())
    with GridFile(path) as f:
        assert f.labels is None and f.instance is None
        with pytest.raises(GridnavError, match=r"has no segmentation.*--segmentation"):
            f.segmentation(0)
    for version in ("1.0", "1.1"):
        with h5py.File(path, "r+") as f:
            f.attrs["schema_version"] = version
        assert validate(path) == [], version
        with GridFile(path) as f:
            assert f.schema_version == version


@pytest.mark.parametrize("damage, message", [
    (lambda f: f["observations/class"].__setitem__((2, 0, 0, 0), 2), "observations/class of state 2 differs"),
    (lambda f: f["observations/instance"].__setitem__((4, 1, 0, 0), 9), "state 4 holds id 9, outside the label"),
    (lambda f: f.attrs.__setitem__("schema_version", "1.1"), "schema_version is 1.1 but the file has segmentation"),
    (lambda f: f.__delitem__("labels/instance_class"), "lacks labels/instance_class"),
    (lambda f: f.__delitem__("observations/class"), "lacks observations/class"),
])
def test_validate_names_what_is_wrong_with_the_segmentation(tmp_path, damage, message):
    path = tmp_path / "seg.h5"
    write_grid(path, segmented())
    with h5py.File(path, "r+") as f:
        damage(f)
    problems = validate(path)
    assert any(message in p for p in problems), problems


@pytest.mark.parametrize("labels, message", [
    (Labels(["wall", "chair"], [0, 1], ["background", "x"]), "instance_name\\[0\\] must be 'background'"),
    (Labels(["background", "a", "a"], [0, 1, 1], ["background", "x"]), "unique names"),
    (Labels(["background", "a"], [0, 3], ["background", "x"]), "not a class id"),
    (Labels(["background", "a"], [0, 0], ["background", "x"]), "0 for the background .* and only for it"),
])
def test_the_writer_refuses_an_inconsistent_label_table(tmp_path, labels, message):
    grid = segmented()
    header = grid.header
    header.labels = labels
    with pytest.raises(GridnavError, match=message):
        GridWriter(tmp_path / "bad.h5", header)
    assert not list(tmp_path.iterdir())


def test_the_writer_refuses_label_maps_that_disagree_with_the_table(tmp_path):
    grid = segmented()
    with pytest.raises(GridnavError, match="class differs from its instance"):
        with GridWriter(tmp_path / "bad.h5", grid.header) as writer:
            writer.write_views(0, grid.rgb[:2], grid.view_pose[:2], None, None, grid.instance[:2],
                               np.zeros_like(grid.classes[:2]))
    with pytest.raises(GridnavError, match="give instance and classes with the views"):
        with GridWriter(tmp_path / "bad.h5", grid.header) as writer:
            writer.write_views(0, grid.rgb[:2], grid.view_pose[:2])
    assert not list(tmp_path.iterdir())


def test_part_files_carry_the_labels_into_the_merged_file(tmp_path):
    grid = segmented()
    n = grid.num_states
    header = grid.header
    header.provenance = {"command": "gridnav render-scene"}
    parts = []
    for index, (start, stop) in enumerate([(0, n // 2), (n // 2, n)]):
        path = tmp_path / f"part{index}.h5"
        with PartWriter(path, header, start, stop, 2) as part:
            part.write_views(0, grid.rgb[start:stop], grid.view_pose[start:stop], None, None,
                             grid.instance[start:stop], grid.classes[start:stop])
        parts.append(path)
    merge_parts(parts, tmp_path / "merged.h5", echo=lambda line: None)
    assert validate(tmp_path / "merged.h5") == []
    merged = load_grid(tmp_path / "merged.h5")
    assert merged.labels == LABELS and np.array_equal(merged.instance, grid.instance)


def test_preview_overlays_the_classes_and_refuses_a_file_without_segmentation(tmp_path):
    path = tmp_path / "seg.h5"
    write_grid(path, segmented(size=16))
    plain = tmp_path / "plain.h5"
    write_grid(plain, make_grid(size=16))
    runner = CliRunner()
    shown = {}
    for overlay in ("none", "class"):
        result = runner.invoke(main, ["preview", str(path), "-o", str(tmp_path / f"{overlay}.png"), "--overlay",
                                      overlay])
        assert result.exit_code == 0, result.output
        import cv2

        shown[overlay] = cv2.imread(str(tmp_path / f"{overlay}.png"))
    assert shown["none"].shape != shown["class"].shape or (shown["none"] != shown["class"]).any()
    refused = runner.invoke(main, ["preview", str(plain), "-o", str(tmp_path / "p.png"), "--overlay", "class"])
    assert refused.exit_code == 1 and "has no segmentation" in refused.output and "Traceback" not in refused.output
    assert not (tmp_path / "p.png").exists()
