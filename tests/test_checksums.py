"""Checksums of each dataset's stored bytes: recorded by every writer, checked by validate --verify."""

import hashlib

import h5py
from click.testing import CliRunner
from conftest import make_grid

from gridnav.cli import main
from gridnav.data.annotate import Card, annotate
from gridnav.data.checksums import ATTR, stored_sha256, verify
from gridnav.data.dataset import write_grid


def written(tmp_path, **kw):
    path = tmp_path / "g.h5"
    write_grid(path, make_grid(**kw))
    return path


def test_every_dataset_carries_the_sha256_of_its_stored_bytes(tmp_path):
    path = written(tmp_path, depth=True)
    with h5py.File(path, "r") as f:
        names = []
        f.visititems(lambda name, item: names.append(name) if isinstance(item, h5py.Dataset) else None)
        assert "observations/depth" in names and all(len(f[name].attrs[ATTR]) == 64 for name in names)
        rgb = f["observations/rgb"]  # by the documented recipe, with plain h5py: raw chunks in offset order
        chunks = []
        rgb.id.chunk_iter(lambda info: chunks.append(info.chunk_offset))
        digest = hashlib.sha256()
        for offset in sorted(chunks):
            digest.update(rgb.id.read_direct_chunk(offset)[1])
        assert digest.hexdigest() == rgb.attrs[ATTR] == stored_sha256(rgb)
        cell = f["states/cell"]  # contiguous: the data bytes
        assert hashlib.sha256(cell[()].tobytes()).hexdigest() == cell.attrs[ATTR]
    assert verify(path) == ([], [])


def test_compressed_files_verify_too(tmp_path):
    path = tmp_path / "z.h5"
    write_grid(path, make_grid(), compression="gzip")
    assert verify(path) == ([], [])


def test_verify_names_the_dataset_whose_bytes_changed(tmp_path):
    path = written(tmp_path)
    with h5py.File(path, "r+") as f:  # a valid rewrite of one view: HDF5's own checks pass
        f["observations/rgb"][3, 1] = 255 - f["observations/rgb"][3, 1]
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert result.exit_code == 0  # the schema and Fletcher-32 checks cannot see it
    result = CliRunner().invoke(main, ["validate", "--verify", str(path)])
    assert result.exit_code == 1
    assert "observations/rgb: its stored bytes differ from the checksum recorded" in result.output
    assert "graph/" not in result.output  # only the changed dataset is named


def test_a_flipped_byte_on_disk_is_found(tmp_path):
    path = written(tmp_path)
    with h5py.File(path, "r") as f:
        where = f["states/pose"].id.get_offset()
    data = bytearray(path.read_bytes())
    data[where + 5] ^= 0x01
    path.write_bytes(bytes(data))
    problems, _ = verify(path)
    assert len(problems) == 1 and problems[0].startswith("states/pose:")


def test_annotating_keeps_the_checksums_true(tmp_path):
    path = written(tmp_path)
    annotate(path, Card(license="MIT", title="L room"))
    assert verify(path) == ([], [])


def test_a_file_without_checksums_says_so(tmp_path):
    path = written(tmp_path)
    with h5py.File(path, "r+") as f:
        for name in ("observations/rgb", "graph/next_state"):
            del f[name].attrs[ATTR]
    problems, unverified = verify(path)
    assert problems == [] and unverified == ["graph/next_state", "observations/rgb"]
    result = CliRunner().invoke(main, ["validate", "--verify", str(path)])
    assert result.exit_code == 0 and "2 datasets have no checksum" in result.output
    with h5py.File(path, "r+") as f:
        f["states/cell"].attrs[ATTR] = "not hex"
    result = CliRunner().invoke(main, ["validate", "--verify", str(path)])
    assert result.exit_code == 1 and "is not 64 hex digits" in result.output
    assert CliRunner().invoke(main, ["validate", str(path)]).exit_code == 0
