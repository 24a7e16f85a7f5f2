"""Part files: the views of one render shard's range of states (``render-scene --shard I/N``),
and ``gridnav merge``, which writes the grid file of a complete set of them.

A part file (schema ``gridnav.grid.part``) holds the final file's header (JSON plus the
states' arrays, :meth:`gridnav.data.layout.Header.part`) and the views and poses of states
``start .. stop - 1``. ``merge`` checks that the parts come from the same scene and options,
that they cover every state exactly once, and writes the grid file. Needs no MuJoCo.
"""

import json
from pathlib import Path

import h5py
import numpy as np

from gridnav.data.card import Card
from gridnav.data.dataset import LABEL_COMPRESSION, GridWriter, StagedFile
from gridnav.data.hdf5 import READ_ERRORS, open_problems, storage_problems, unreadable
from gridnav.data.layout import Header
from gridnav.errors import GridnavError
from gridnav.outputs import check_free_space, provenance_path, refuse_inputs

PART_SCHEMA = "gridnav.grid.part"


class PartWriter(StagedFile):
    """A shard's part file: the final file's ``header`` and the views of states ``start ..
    stop - 1``, published atomically (:class:`~gridnav.data.dataset.StagedFile`)."""

    def __init__(self, path, header: Header, start: int, stop: int, shard_count: int):
        self._stage(path)
        k, h, w = header.num_views, header.camera.height, header.camera.width
        channels = 3 + (4 if header.depth else 0) + (4 if header.labels else 0)
        check_free_space(self.path, (stop - start) * k * h * w * channels, "the part file")
        self._file = h5py.File(self._tmp, "w")
        try:
            self._write_header(*header.part(shard_count), start, stop, k, h, w, header.depth)
            if header.appearance:
                self._file.create_dataset("appearance", shape=(stop - start, k, len(header.appearance.columns)),
                                          dtype=np.float32)
            if header.labels:
                for name in ("instance", "class"):
                    self._file.create_dataset(name, shape=(stop - start, k, h, w), dtype=np.uint16,
                                              chunks=(1, k, h, w), fletcher32=True, **LABEL_COMPRESSION)
        except BaseException:
            self.discard()
            raise

    def _write_header(self, header, arrays, start, stop, k, h, w, depth):
        f = self._file
        f.attrs["schema"] = PART_SCHEMA
        f.attrs["header"] = json.dumps(header, sort_keys=True)
        f.attrs["start"], f.attrs["stop"] = start, stop
        for name, value in arrays.items():
            f.create_dataset(f"header/{name}", data=value)
        m = stop - start
        f.create_dataset("rgb", shape=(m, k, h, w, 3), dtype=np.uint8, chunks=(1, k, h, w, 3), fletcher32=True)
        f.create_dataset("pose", shape=(m, k, 3), dtype=np.float32)
        if depth:
            f.create_dataset("depth", shape=(m, k, h, w), dtype=np.float32, chunks=(1, k, h, w), fletcher32=True)

    def write_views(self, offset, rgb, pose, valid, depth, instance=None, classes=None, appearance=None):
        """The views of states ``start + offset ..`` (and their label maps where the header has
        labels); ``valid`` is not stored (every view of a rendered scene is valid)."""
        self._file["rgb"][offset:offset + len(rgb)] = rgb
        self._file["pose"][offset:offset + len(rgb)] = pose
        if depth is not None:
            self._file["depth"][offset:offset + len(rgb)] = depth
        if instance is not None:
            self._file["instance"][offset:offset + len(rgb)] = instance
            self._file["class"][offset:offset + len(rgb)] = classes
        if appearance is not None:
            self._file["appearance"][offset:offset + len(rgb)] = appearance


def merge_parts(parts, output, echo=print, card=None) -> dict:
    """Write the grid file of a complete set of part files (see the module docstring); its
    dataset card is the parts' with the fields ``card`` sets replaced."""
    refuse_inputs(output, parts)
    opened = []
    try:
        for path in parts:
            problem = open_problems(path)
            if problem:
                raise GridnavError(f"{path}: {problem}")
            f = h5py.File(path, "r")
            opened.append((Path(path), f))
            if f.attrs.get("schema") != PART_SCHEMA:
                raise GridnavError(f"{path}: not a render-scene part file (expected schema {PART_SCHEMA!r}; "
                                   f"make parts with gridnav render-scene --shard I/N)")
        parsed = {path: _part_contents(path, f) for path, f in opened}
        first_path, _ = opened[0]
        header, arrays, _, _ = parsed[first_path]
        for path, _ in opened[1:]:
            other_header, other_arrays, _, _ = parsed[path]
            if other_header != header or set(other_arrays) != set(arrays) or any(
                    not np.array_equal(other_arrays[name], value) for name, value in arrays.items()):
                raise GridnavError(f"{path}: made from another scene or other options than {first_path}; "
                                   f"render every shard with the same command")
        missing = [key for key in ("cell", "rotation", "pose", "next_state") if key not in arrays]
        if missing:
            raise GridnavError(f"{first_path}: the part file lacks header/{', header/'.join(missing)}; render it again")
        n = len(arrays["cell"])
        ranges = _covering(output, n, sorted((parsed[path][2], parsed[path][3], path) for path, _ in opened),
                           header.get("shard_count"))
        try:
            final = Header.from_part(header, arrays)
            final.provenance["merged_from"] = [provenance_path(p) for _, _, p in ranges]
            final.card = final.card.merged(card or Card())
        except (KeyError, TypeError, ValueError) as error:
            raise GridnavError(f"{first_path}: the part file's header is incomplete ({error!r}); "
                               f"render it again") from None
        by_path = {path: f for path, f in opened}
        with GridWriter(output, final) as writer:
            for start, stop, path in ranges:
                f = by_path[path]
                for offset in range(0, stop - start, 64):
                    end = min(offset + 64, stop - start)
                    try:
                        rgb, pose = f["rgb"][offset:end], f["pose"][offset:end]
                        views_depth = f["depth"][offset:end] if "depth" in f else None
                        labels = ((f["instance"][offset:end], f["class"][offset:end]) if final.labels
                                  else (None, None))
                        appearance = f["appearance"][offset:end] if final.appearance else None
                    except READ_ERRORS as error:
                        raise GridnavError(f"{path}: {unreadable(error)}") from None
                    writer.write_views(start + offset, rgb, pose, None, views_depth, *labels, appearance)
    finally:
        for _, f in opened:
            f.close()
    echo(f"{output}: merged {len(opened)} parts, {n} states")
    return {"states": n, "parts": len(opened)}


def _covering(output, n: int, ranges: list, shard_count) -> list:
    """``ranges`` ((start, stop, path), sorted), checked to cover states 0..n-1 exactly once."""
    covered = 0
    for start, stop, path in ranges:
        if start != covered:
            what = (f"states {covered}..{start - 1} are missing" if start > covered
                    else f"{path} overlaps another part")
            raise GridnavError(f"{output}: the parts do not cover every state once: {what}")
        covered = stop
    if covered != n:
        raise GridnavError(f"{output}: the parts do not cover every state once: states {covered}..{n - 1} "
                           f"are missing (expected {shard_count} parts)")
    return ranges


def _part_contents(path, f):
    """(header, header arrays, start, stop) of an open part file, each problem naming it."""
    try:
        header = json.loads(f.attrs["header"])
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
        arrays = {name: f[f"header/{name}"][()] for name in f["header"]}
        start, stop = int(f.attrs["start"]), int(f.attrs["stop"])
        for name in (("rgb", "pose") + (("instance", "class") if header.get("labels") else ())
                     + (("appearance",) if header.get("appearance") else ())):
            if not isinstance(f.get(name), h5py.Dataset) or len(f[name]) != stop - start:
                raise KeyError(f"dataset {name!r} of {stop - start} states")
            unwritten = storage_problems(name, f[name])
            if unwritten:
                raise GridnavError(f"{path}: {unwritten[0]} (the shard did not finish); render it again")
    except GridnavError:
        raise
    except (KeyError, ValueError, TypeError) as error:
        raise GridnavError(f"{path}: the part file is damaged or incomplete (missing or bad {error}); render the "
                           f"shard again") from None
    except READ_ERRORS as error:
        raise GridnavError(f"{path}: {unreadable(error)}") from None
    return header, arrays, start, stop
