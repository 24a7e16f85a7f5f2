"""Grid files over HTTP, against a server on the loopback interface: lazy range reads, the
commands that read a file, the training cache, and one clear line for each server fault."""

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_grid
from http_server import serving

from gridnav.cli import main
from gridnav.data.dataset import GridFile, load_grid, write_grid
from gridnav.data.remote import RemoteError, fetch


@pytest.fixture
def served(tmp_path):
    """A server for a folder holding room.h5 (64x64 views: about 1 MB), small.h5 (the same
    room with one 16x16 view a state: what a command's handling of a URL needs) and a text file."""
    folder = tmp_path / "site"
    folder.mkdir()
    write_grid(folder / "room.h5", make_grid(size=64, views=4, name="room"))
    write_grid(folder / "small.h5", make_grid(size=16, views=1, name="room"))
    (folder / "notes.txt").write_text("not a grid file\n" * 1000)
    with serving(folder) as server:
        server.folder = folder
        yield server


def test_a_grid_file_reads_over_http_lazily(served):
    url = f"{served.url}/room.h5"
    size = (served.folder / "room.h5").stat().st_size
    with GridFile(url) as remote, GridFile(served.folder / "room.h5") as local:
        assert remote.path == url and remote.env_name == "room" and remote.size_bytes == size
        np.testing.assert_array_equal(remote.views(7), local.views(7))
        np.testing.assert_array_equal(remote.next_state, local.next_state)
        assert remote.transferred_bytes < size / 2  # metadata and one state's chunk, not the file
    grid = load_grid(url)
    np.testing.assert_array_equal(grid.rgb, load_grid(served.folder / "room.h5").rgb)


def test_the_commands_that_read_a_file_take_a_url(served, tmp_path):
    url = f"{served.url}/small.h5"
    runner = CliRunner()
    result = runner.invoke(main, ["info", url])
    assert result.exit_code == 0 and "room (sim)" in result.output and url in result.output
    facts = json.loads(runner.invoke(main, ["info", "--json", url]).output)
    assert facts["file_size_bytes"] == (served.folder / "small.h5").stat().st_size
    result = runner.invoke(main, ["validate", "--verify", url])
    assert result.exit_code == 0 and "every dataset's bytes as written" in result.output, result.output
    result = runner.invoke(main, ["preview", url, "-o", str(tmp_path / "p.png")])
    assert result.exit_code == 0 and cv2.imread(str(tmp_path / "p.png")) is not None
    result = runner.invoke(main, ["card", url, "-o", str(tmp_path / "README.md")])
    assert result.exit_code == 0 and "`small.h5`" in (tmp_path / "README.md").read_text()
    result = runner.invoke(main, ["export", "--format", "zhu2017", url, "-o", str(tmp_path / "zhu.h5")])
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("mode, path, message", [
    ("no-ranges", "room.h5", "ignores range requests"),
    ("ranges", "missing.h5", "HTTP 404 Not Found"),
    ("ranges", "notes.txt", "not an HDF5 file"),
    ("cut", "room.h5", "the connection failed while reading bytes"),
    ("changes", "room.h5", "the file changed on the server"),
])
def test_each_server_fault_is_one_line_naming_the_url(served, tmp_path, mode, path, message):
    served.mode = mode
    url = f"{served.url}/{path}"
    for args in (["info", url], ["preview", url, "-o", str(tmp_path / "p.png")], ["validate", url]):
        served.requests = 0
        result = CliRunner().invoke(main, args)
        assert result.exit_code == 1, (args, result.output)
        lines = [line for line in result.output.splitlines() if line.strip()]
        problem = lines[0]
        assert message in problem and url in problem and "Traceback" not in result.output, result.output
        assert len(lines) == (2 if args[0] == "validate" else 1)  # validate adds its count of bad files
    assert not (tmp_path / "p.png").exists() and not list(tmp_path.glob(".*partial*"))


def test_the_training_cache_downloads_once_and_verifies(served, tmp_path):
    url = f"{served.url}/room.h5"
    cache = tmp_path / "cache"
    local = fetch(url, cache)
    assert local.read_bytes() == (served.folder / "room.h5").read_bytes()
    served.requests = 0
    assert fetch(url, cache) == local and served.requests == 1  # one probe: unchanged, reused
    # a damaged copy on the server is refused by its checksums
    data = bytearray((served.folder / "room.h5").read_bytes())
    with GridFile(served.folder / "room.h5") as grid:
        where = grid._file["states/pose"].id.get_offset()
    data[where + 3] ^= 0xFF
    (served.folder / "room.h5").write_bytes(bytes(data))
    with pytest.raises(RemoteError, match="does not match its checksums"):
        fetch(url, cache)
    assert not list(cache.glob(".*partial*"))


@pytest.mark.slow
def test_train_and_evaluate_read_their_data_from_a_url(served, tmp_path, monkeypatch):
    url = f"{served.url}/room.h5"
    run = tmp_path / "run"
    monkeypatch.setenv("GRIDNAV_CACHE", "")  # --cache sets it for the process: restored after the test
    result = CliRunner().invoke(main, ["train", "--data", url, "--out", str(run), "--steps", "200", "--workers", "1",
                                       "--envs-per-worker", "2", "--image-size", "40", "--pretrain-samples", "0",
                                       "--no-progress", "--cache", str(tmp_path / "cache")])
    assert result.exit_code == 0, result.output
    assert json.loads((run / "config.json").read_text())["data"] == [url]
    assert len(list((tmp_path / "cache").glob("*-room.h5"))) == 1
    monkeypatch.delenv("GRIDNAV_CACHE")
    served.sent = 0
    result = CliRunner().invoke(main, ["evaluate", str(run), "--episodes", "4"])  # over HTTP, no cache
    assert served.sent > 0
    assert result.exit_code == 0, result.output
