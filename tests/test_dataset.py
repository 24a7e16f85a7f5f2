import json
import os
import signal
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest
from conftest import make_grid

from gridnav.data import dataset
from gridnav.data.dataset import GridFile, GridWriter, load_grid, write_grid
from gridnav.data.validate import validate
from gridnav.errors import GridFileError, GridnavError


@pytest.mark.parametrize("depth", [False, True])
def test_round_trip(tmp_path, depth):
    grid = make_grid(depth=depth, views=3)
    path = tmp_path / "g.h5"
    write_grid(path, grid)
    back = load_grid(path)
    for name in ("cell", "rotation", "pose", "next_state", "shortest_path", "rgb", "view_pose", "valid"):
        np.testing.assert_array_equal(getattr(back, name), getattr(grid, name), err_msg=name)
    if depth:
        np.testing.assert_array_equal(back.depth, grid.depth)
    else:
        assert back.depth is None
    assert (back.env_name, back.source, back.grid_step_m) == (grid.env_name, grid.source, grid.grid_step_m)
    assert back.noise == grid.noise
    assert back.provenance == grid.provenance
    np.testing.assert_allclose(back.camera.intrinsics, grid.camera.intrinsics)
    assert validate(path) == []


def test_lazy_reader_reads_one_state_per_chunk(grid_file):
    grid = make_grid()
    with GridFile(grid_file) as f:
        assert f.rgb.chunks == (1,) + f.rgb.shape[1:]
        np.testing.assert_array_equal(f.views(5), grid.rgb[5])
        assert f.image_size == (8, 8) and f.num_views == 2 and f.num_states == grid.num_states
        np.testing.assert_array_equal(f.shortest_path[3], grid.shortest_path[3])


def test_file_layout_is_plain_h5py(grid_file):
    with h5py.File(grid_file, "r") as f:
        assert f.attrs["schema"] == "gridnav.grid"
        assert f.attrs["schema_version"] == "1.2"
        assert list(f.attrs["action_names"]) == ["forward", "backward", "turn_left", "turn_right"]
        assert json.loads(f.attrs["provenance"])["seed"] == 0
        assert f["graph/shortest_path"].dtype == np.int16
        assert f["camera"].attrs["intrinsics"].shape == (3, 3)


def _writer(path, grid, **kw):
    return GridWriter(path, env_name=grid.env_name, source=grid.source, grid_step_m=grid.grid_step_m,
                      cell=grid.cell, rotation=grid.rotation, pose=grid.pose, next_state=grid.next_state,
                      camera=grid.camera, num_views=grid.num_views, **kw)


def test_writer_computes_shortest_paths(tmp_path):
    grid = make_grid()
    path = tmp_path / "g.h5"
    with _writer(path, grid) as w:
        w.write_views(0, grid.rgb, grid.view_pose, grid.valid)
    np.testing.assert_array_equal(load_grid(path).shortest_path, grid.shortest_path)


def test_unfinished_writer_leaves_nothing(tmp_path):
    grid = make_grid()
    path = tmp_path / "g.h5"
    with pytest.raises(GridnavError, match="never written"):
        with _writer(path, grid) as w:
            w.write_views(0, grid.rgb[:3], grid.view_pose[:3])
    assert list(tmp_path.iterdir()) == []


def test_error_inside_writer_leaves_old_file_intact(grid_file):
    before = grid_file.read_bytes()
    grid = make_grid(seed=5)
    with pytest.raises(RuntimeError):
        with _writer(grid_file, grid) as w:
            w.write_views(0, grid.rgb[:2], grid.view_pose[:2])
            raise RuntimeError("interrupted")
    assert grid_file.read_bytes() == before
    assert sorted(p.name for p in grid_file.parent.iterdir()) == [grid_file.name]


def test_bad_views_are_refused(tmp_path):
    grid = make_grid()
    with _writer(tmp_path / "g.h5", grid) as w:
        with pytest.raises(GridnavError, match="views must be"):
            w.write_views(0, grid.rgb[:, :, :4], grid.view_pose)
        with pytest.raises(GridnavError, match="outside"):
            w.write_views(grid.num_states, grid.rgb[:1], grid.view_pose[:1])
        w.write_views(0, grid.rgb, grid.view_pose, grid.valid)


@pytest.mark.slow
@pytest.mark.parametrize("existing", [False, True])
def test_killed_writer_leaves_nothing_at_target(tmp_path, existing):
    """A writer process killed mid-write (SIGKILL: no cleanup runs) never leaves a file at the target."""
    target = tmp_path / "out.h5"
    if existing:
        write_grid(target, make_grid(seed=9))
        before = target.read_bytes()
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(os.path.dirname(__file__))!r})
        from conftest import make_grid
        from gridnav.data.dataset import GridWriter
        grid = make_grid()
        w = GridWriter({str(target)!r}, env_name="x", source="sim", grid_step_m=grid.grid_step_m,
                       cell=grid.cell, rotation=grid.rotation, pose=grid.pose, next_state=grid.next_state,
                       camera=grid.camera, num_views=grid.num_views)
        w.write_views(0, grid.rgb[:4], grid.view_pose[:4])
        print("half written", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "half written"
        assert any(p.name.startswith(".out.h5.partial-") for p in tmp_path.iterdir())
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        proc.kill()
    if existing:
        assert target.read_bytes() == before
        assert validate(target) == []
    else:
        assert not target.exists()


def test_load_refuses_what_does_not_fit_in_memory(grid_file, monkeypatch):
    monkeypatch.setattr(dataset, "available_memory", lambda: 1000)
    with pytest.raises(GridFileError, match="GiB of memory"):
        load_grid(grid_file)
    with GridFile(grid_file) as f:  # lazy opening still works
        assert f.views(0).shape == (2, 8, 8, 3)


def test_writer_rejects_bad_metadata(tmp_path):
    grid = make_grid()
    with pytest.raises(GridnavError, match="source"):
        GridWriter(tmp_path / "g.h5", env_name="x", source="film", grid_step_m=0.5, cell=grid.cell,
                   rotation=grid.rotation, pose=grid.pose, next_state=grid.next_state, camera=grid.camera,
                   num_views=2)
    with pytest.raises(GridnavError, match="does not exist"):
        write_grid(tmp_path / "missing" / "g.h5", grid)


@pytest.mark.parametrize("compression", ["lzf", "gzip"])
def test_compressed_images_round_trip(tmp_path, compression):
    grid = make_grid(depth=True)
    path = tmp_path / "g.h5"
    write_grid(path, grid, compression=compression)
    back = load_grid(path)
    np.testing.assert_array_equal(back.rgb, grid.rgb)
    np.testing.assert_array_equal(back.depth, grid.depth)
    with h5py.File(path) as f:
        assert f["observations/rgb"].compression == compression
    with pytest.raises(GridnavError, match="compression must be one of"):
        write_grid(tmp_path / "h.h5", grid, compression="zstd")
