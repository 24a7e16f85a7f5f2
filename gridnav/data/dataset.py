"""Grid environment files (HDF5 schema v1): an atomic writer and a lazy or in-memory reader.

The layout is documented in ``data/README.md``; :mod:`gridnav.data.schema` holds its constants
and :mod:`gridnav.data.validate` its checks. A minimal round trip::

    write_grid("kitchen.h5", grid)          # grid: a Grid held in memory
    with GridFile("kitchen.h5") as f:       # metadata and graph now, images on demand
        views = f.views(17)                 # (K, H, W, 3) uint8
    grid = load_grid("kitchen.h5")          # everything in memory
"""

import math
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from gridnav import __version__
from gridnav.data import checksums, layout
from gridnav.data.card import Card
from gridnav.data.grid import iter_shortest_paths
from gridnav.data.hdf5 import (
    READ_ERRORS,
    open_problems,
    read_rows,  # noqa: F401  (public here too)
    unreadable,
)
from gridnav.data.layout import Appearance, Camera, Header, Labels, Noise, Occupancy
from gridnav.data.schema import (
    NOISE_MODELS,
    SCHEMA_VERSION,
    SOURCES,
    distance_dtype,
)
from gridnav.data.transport import is_url, open_hdf5, source_name
from gridnav.data.validate import index_problems, layout_problems
from gridnav.errors import GridFileError, GridnavError
from gridnav.outputs import (  # noqa: F401 (public)
    atomic_output,
    check_free_space,
    check_output,
    deferred_signals,
    discard,
    mark_hdf5_unclosed,
    partial_path,
    publish,
)

#: Filters of the image datasets by name. The default, none, was chosen with
#: ``tools/bench_storage.py`` (figures in ``data/README.md``): on real photos gzip saves 12%
#: of the size and makes a random one-state read 30 times slower.
IMAGE_COMPRESSION = {
    "none": {},
    "lzf": {"compression": "lzf"},
    "gzip": {"compression": "gzip", "compression_opts": 1},
}
#: Distances compress by an order of magnitude: byte shuffle, then gzip.
DISTANCE_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
#: Every chunked dataset gridnav writes carries HDF5's Fletcher-32 checksum per chunk, so that
#: a reader (``gridnav validate`` reads every chunk) detects bytes changed after writing.
CHECKSUM = {"fletcher32": True}
#: Label maps are mostly runs of a few ids: gzip makes them a small share of the views' size.
LABEL_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}
#: Target size of a chunk of ``graph/shortest_path`` rows.
DISTANCE_CHUNK_BYTES = 1 << 20


@dataclass
class Grid:
    """One grid environment held in memory; the fields mirror the file (``data/README.md``).

    cell : (N, 2) int32; rotation : (N,) uint8; pose : (N, 3) float32 nominal x, y, yaw
    rgb : (N, K, H, W, 3) uint8; view_pose : (N, K, 3) float32; valid : (N, K) bool
    next_state : (N, 4) int32; shortest_path : (N, N) int16 or int32
    depth : (N, K, H, W) float32 metres, optional
    instance, classes : (N, K, H, W) uint16 label maps (schema 1.2), optional, with ``labels``
    appearance_values : (N, K, P) float32 drawn appearance (schema 1.2), optional, with ``appearance``
    """

    env_name: str
    source: str
    grid_step_m: float
    cell: np.ndarray
    rotation: np.ndarray
    pose: np.ndarray
    next_state: np.ndarray
    shortest_path: np.ndarray
    rgb: np.ndarray
    view_pose: np.ndarray
    valid: np.ndarray
    camera: Camera
    noise: Noise = field(default_factory=Noise)
    provenance: dict = field(default_factory=dict)
    depth: np.ndarray | None = None
    occupancy: Occupancy | None = None
    created_with: str = __version__
    schema_version: str = SCHEMA_VERSION
    card: Card = field(default_factory=Card)
    instance: np.ndarray | None = None
    classes: np.ndarray | None = None
    labels: Labels | None = None
    appearance_values: np.ndarray | None = None
    appearance: Appearance | None = None

    @property
    def num_states(self) -> int:
        return len(self.cell)

    @property
    def num_views(self) -> int:
        return self.rgb.shape[1]

    @property
    def header(self) -> Header:
        """Everything but the views and distances, as :class:`GridWriter` takes it."""
        return Header(env_name=self.env_name, source=self.source, grid_step_m=self.grid_step_m, cell=self.cell,
                      rotation=self.rotation, pose=self.pose, next_state=self.next_state, camera=self.camera,
                      num_views=self.num_views, noise=self.noise, provenance=self.provenance,
                      depth=self.depth is not None, occupancy=self.occupancy, card=self.card,
                      labels=self.labels if self.instance is not None else None,
                      appearance=self.appearance if self.appearance_values is not None else None)


class StagedFile:
    """An HDF5 file written under a temporary name in the target's folder
    (``.NAME.partial-PID``) and renamed onto the target only when it is complete, so that an
    interrupted or failed write never leaves a file at the target path (an existing file
    there stays as it was). Used as a context manager, it commits on a clean exit and
    discards the temporary file on an exception. Subclasses check what they wrote in
    :meth:`commit` before :meth:`_publish`."""

    def _stage(self, path):
        self.path = Path(path)
        self._file = None
        self._tmp = partial_path(self.path)  # first: a read-only folder is named as such, stale temporaries go

    def commit(self):
        self._publish()

    def _publish(self, before_close=None):
        """Flush, close and rename the file onto the target (``before_close(file)`` first,
        signals deferred); on any failure the temporary is removed and the target left as it was."""
        if self._file is None:
            return
        try:
            with deferred_signals():
                if before_close is not None:
                    before_close(self._file)
                self._file.close()
                self._file = None
                publish(self._tmp, self.path)
        except BaseException:
            self.discard()
            raise

    def discard(self):
        """Drop the temporary file; the target path is left as it was. Idempotent."""
        discard(self._tmp)  # first: frees the space even if closing fails on a full disk
        if self._file is not None:
            try:
                self._file.close()
            except Exception:  # a failed close of a file already removed (a full disk): nothing to keep
                mark_hdf5_unclosed()
            finally:
                self._file = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.commit()
        else:
            self.discard()


class GridWriter(StagedFile):
    """Write one grid file, views a block of states at a time, atomically (:class:`StagedFile`).

    Everything but the views is given up front, as a :class:`~gridnav.data.layout.Header`
    (or its fields as keywords); :meth:`write_views` then fills the views in any order, and
    :meth:`commit` publishes the file (flushed and fsynced) only when every state is written.

    shortest_path : (N, N), or None to compute it here by breadth-first search.
    """

    def __init__(self, path, header: Header | None = None, *, shortest_path=None, compression: str = "none",
                 **fields):
        header = Header(**fields) if header is None else header
        self.path = Path(path)
        self.card = (header.card or Card()).checked(str(self.path))
        cell = np.asarray(header.cell, dtype=np.int32)
        n = len(cell)
        noise = header.noise or Noise()
        camera, num_views = header.camera, header.num_views
        _check_metadata(self.path, header.source, header.grid_step_m, camera, noise, n, num_views)
        _check_graph(self.path, cell, header.rotation, header.next_state, header.pose)
        problems = header.labels.problems() if header.labels is not None else []
        if header.appearance is not None and not header.appearance.columns:
            problems.append("an appearance record needs at least one column")
        if problems:
            raise GridnavError(f"{self.path}: {problems[0]}; nothing was written")
        if compression not in IMAGE_COMPRESSION:
            raise GridnavError(f"{self.path}: compression must be one of {list(IMAGE_COMPRESSION)}, "
                               f"got {compression!r}")
        self._image_filters = IMAGE_COMPRESSION[compression]
        self.num_states, self.num_views = n, int(num_views)
        self.image_shape = (int(camera.height), int(camera.width))
        self._written = np.zeros(n, dtype=bool)
        h, w = self.image_shape
        pixels = n * self.num_views * h * w
        self._stage(self.path)
        images = pixels * (3 + (4 if header.depth else 0)) * (1 if compression == "none" else 0.5)
        images += pixels * (1 if header.labels is not None else 0)  # two uint16 maps, gzip-compressed
        check_free_space(self.path, int(images + n * n // 5 + 64 * n * self.num_views), "the grid file")
        try:
            self._file = h5py.File(self._tmp, "w")
            self._write_header(header, cell, noise, shortest_path)
        except BaseException:
            self.discard()
            raise

    def _write_header(self, header: Header, cell, noise, shortest_path):
        f, n, k = self._file, self.num_states, self.num_views
        h, w = self.image_shape
        f.attrs.update(header.root_attrs(__version__, self.card))
        rotation = np.asarray(header.rotation, dtype=np.uint8)
        next_state = np.asarray(header.next_state, dtype=np.int32)
        f.create_dataset(layout.CELL, data=cell)
        f.create_dataset(layout.ROTATION, data=rotation)
        f.create_dataset(layout.POSE, data=np.asarray(header.pose, dtype=np.float32))
        f.create_dataset(layout.NEXT_STATE, data=next_state)
        self._write_distances(cell, rotation, next_state, shortest_path)
        f.create_dataset(layout.RGB, shape=(n, k, h, w, 3), dtype=np.uint8, chunks=(1, k, h, w, 3),
                         **self._image_filters, **CHECKSUM)
        small = (min(n, 4096), k)
        f.create_dataset(layout.VIEW_POSE, shape=(n, k, 3), dtype=np.float32, chunks=small + (3,),
                         compression="gzip", **CHECKSUM)
        f.create_dataset(layout.VALID, shape=(n, k), dtype=bool, chunks=small, compression="gzip", **CHECKSUM)
        self._depth = None
        if header.depth:
            self._depth = f.create_dataset(layout.DEPTH, shape=(n, k, h, w), dtype=np.float32,
                                           chunks=(1, k, h, w), **self._image_filters, **CHECKSUM)
        self._labels = None
        if header.labels is not None:
            self._labels = tuple(f.create_dataset(name, shape=(n, k, h, w), dtype=np.uint16, chunks=(1, k, h, w),
                                                  **LABEL_COMPRESSION, **CHECKSUM)
                                 for name in (layout.INSTANCE, layout.CLASS))
            header.labels.write(f)
            self._ids = (len(header.labels.instance_name), header.labels.instance_class)
        self._appearance = None
        if header.appearance is not None:
            p = len(header.appearance.columns)
            self._appearance = np.full((n, k, p), np.nan, dtype=np.float32)
            f.create_dataset(layout.APPEARANCE, shape=(n, k, p), dtype=np.float32,
                             chunks=(min(n, max(1, 65536 // (k * p))), k, p), compression="gzip", **CHECKSUM)
            f[layout.APPEARANCE].attrs.update(header.appearance.attrs())
        # poses and validity are small: kept here and written once, at commit
        self._rgb = f[layout.RGB]  # opened here, not kept from its creation: the file's bytes stay as they were
        self._view_pose = np.zeros((n, k, 3), dtype=np.float32)
        self._valid = np.zeros((n, k), dtype=bool)
        f.create_group(layout.CAMERA).attrs.update(header.camera.attrs())
        f.create_group(layout.NOISE).attrs.update(noise.attrs())
        if header.occupancy is not None:
            occupancy = header.occupancy
            occ = f.create_dataset(layout.OCCUPANCY, data=np.asarray(occupancy.raster, dtype=np.uint8),
                                   compression="gzip", **CHECKSUM)
            occ.attrs["origin"] = np.asarray(occupancy.origin, dtype=np.float64)
            occ.attrs["resolution"] = float(occupancy.resolution)

    def _write_distances(self, cell, rotation, next_state, shortest_path):
        n = self.num_states
        if shortest_path is not None:
            shortest_path = np.asarray(shortest_path)
            dtype = distance_dtype(int(shortest_path.max(initial=0)))
            blocks = [(np.arange(n), shortest_path)]
        else:
            dtype, blocks = np.int16, iter_shortest_paths(cell, rotation, next_state)
        rows = int(np.clip(DISTANCE_CHUNK_BYTES // max(1, 2 * n), 1, max(1, n)))
        dset = self._file.create_dataset(layout.SHORTEST_PATH, shape=(n, n), dtype=dtype,
                                         chunks=(rows, max(1, n)) if n else None, **DISTANCE_COMPRESSION,
                                         **CHECKSUM)
        for states, block in blocks:
            if block.max(initial=0) > np.iinfo(dset.dtype).max:
                raise GridnavError(f"{self.path}: a shortest path is longer than {np.iinfo(dset.dtype).max} actions")
            if len(states) and states[-1] - states[0] == len(states) - 1:
                dset[int(states[0]):int(states[-1]) + 1] = block
            else:
                dset[np.asarray(states)] = block

    def write_views(self, start: int, rgb, pose, valid=None, depth=None, instance=None, classes=None,
                    appearance=None):
        """Store the views of states ``start .. start + B - 1``.

        rgb : (B, K, H, W, 3) uint8; pose : (B, K, 3) actual pose of each view;
        valid : (B, K) bool, default all True; depth : (B, K, H, W) float32 when the file has depth;
        instance, classes : (B, K, H, W) ids of the label table when the file has segmentation
        (each pixel's class must be its instance's); appearance : (B, K, P) the drawn values
        when the file records randomised appearance.
        """
        rgb = np.asarray(rgb)
        b = len(rgb)
        expected = (b, self.num_views) + self.image_shape + (3,)
        if rgb.shape != expected or rgb.dtype != np.uint8:
            raise GridnavError(f"{self.path}: views must be {expected} uint8, got {rgb.shape} {rgb.dtype}")
        if not 0 <= start <= self.num_states - b:
            raise GridnavError(f"{self.path}: states {start}..{start + b - 1} are outside 0..{self.num_states - 1}")
        valid = np.ones((b, self.num_views), dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        self._rgb[start:start + b] = rgb
        self._view_pose[start:start + b] = pose
        self._valid[start:start + b] = valid
        if depth is not None:
            if self._depth is None:
                raise GridnavError(f"{self.path}: depth given but the writer was created with depth=False")
            self._depth[start:start + b] = np.asarray(depth, dtype=np.float32)
        self._given(instance is not None and classes is not None, self._labels is not None, "segmentation",
                    "instance and classes")
        if instance is not None:
            self._write_labels(start, np.asarray(instance), np.asarray(classes), expected[:4])
        self._given(appearance is not None, self._appearance is not None, "an appearance record",
                    "the drawn appearance")
        if appearance is not None:
            appearance = np.asarray(appearance, dtype=np.float32)
            if appearance.shape != (b, self.num_views, self._appearance.shape[2]):
                raise GridnavError(f"{self.path}: appearance must be {(b, self.num_views, self._appearance.shape[2])}, "
                                   f"got {appearance.shape}")
            self._appearance[start:start + b] = appearance
        self._written[start:start + b] = True

    def _given(self, given: bool, made: bool, part: str, what: str):
        """Refuse views that bring ``what`` to a file made without ``part``, or lack it for one made with it."""
        if given != made:
            raise GridnavError(f"{self.path}: the file was created {'with' if made else 'without'} {part}: give "
                               f"{what} {'' if made else 'not '}with the views")

    def _write_labels(self, start, instance, classes, shape):
        count, instance_class = self._ids
        for name, ids in (("instance", instance), ("classes", classes)):
            if ids.shape != shape or not np.issubdtype(ids.dtype, np.integer):
                raise GridnavError(f"{self.path}: {name} must be {shape} integers, got {ids.shape} {ids.dtype}")
        if instance.size and (instance.min() < 0 or instance.max() >= count):
            raise GridnavError(f"{self.path}: instance ids must be in 0..{count - 1} (the label table)")
        if not np.array_equal(instance_class[instance], classes):
            raise GridnavError(f"{self.path}: a pixel's class differs from its instance's in the label table")
        self._labels[0][start:start + len(instance)] = instance
        self._labels[1][start:start + len(instance)] = classes

    def commit(self):
        """Flush, fsync and rename the finished file onto the target path; on any failure
        (a full disk, a signal) the temporary is removed and the target left as it was."""
        if self._file is None:
            return
        try:
            missing = np.flatnonzero(~self._written)
            if len(missing):
                raise GridnavError(f"{self.path}: views of {len(missing)} states were never written "
                                   f"(first: state {missing[0]}); nothing was written")
            bad = np.flatnonzero(~np.isfinite(self._view_pose).all(axis=2)[self._valid])
            if len(bad):
                raise GridnavError(f"{self.path}: {len(bad)} valid views have a pose that is not finite "
                                   f"(NaN or infinite); nothing was written")
        except BaseException:
            self.discard()
            raise
        self._publish(self._finish)

    def _finish(self, f):
        """The small datasets kept in memory, then the checksums of the bytes as stored
        (:mod:`gridnav.data.checksums`)."""
        f[layout.VIEW_POSE][...] = self._view_pose
        f[layout.VALID][...] = self._valid
        if self._appearance is not None:
            f[layout.APPEARANCE][...] = self._appearance
        f.flush()
        checksums.record(f, self._tmp)
        f.flush()


def _check_metadata(path, source, grid_step_m, camera, noise, n, num_views):
    if source not in SOURCES:
        raise GridnavError(f"{path}: source must be one of {SOURCES}, got {source!r}")
    if not (math.isfinite(grid_step_m) and grid_step_m > 0):
        raise GridnavError(f"{path}: grid_step_m must be a finite number > 0, got {grid_step_m}")
    if noise.model not in NOISE_MODELS:
        raise GridnavError(f"{path}: noise model must be one of {NOISE_MODELS}, got {noise.model!r}")
    for name, value in (("ratio", noise.ratio), ("yaw_deg", noise.yaw_deg)):
        if not (math.isfinite(value) and value >= 0):
            raise GridnavError(f"{path}: noise {name} must be a finite number >= 0, got {value}")
    if n < 1 or num_views < 1 or camera.width < 1 or camera.height < 1:
        raise GridnavError(f"{path}: need at least one state, one view and a non-empty image, got N={n}, "
                           f"K={num_views}, {camera.width}x{camera.height}")


def _check_graph(path, cell, rotation, next_state, pose):
    """The values every reader indexes with, and finite nominal poses: refused before writing."""
    problems = index_problems(np.asarray(cell), np.asarray(rotation), np.asarray(next_state))
    if problems:
        raise GridnavError(f"{path}: {problems[0]}; nothing was written")
    if not np.isfinite(np.asarray(pose, dtype=np.float64)).all():
        raise GridnavError(f"{path}: states/pose must be finite; nothing was written")


def write_grid(path, grid: Grid, *, block: int = 64, compression: str = "none"):
    """Write a :class:`Grid` held in memory to ``path`` atomically."""
    with GridWriter(path, grid.header, shortest_path=grid.shortest_path, compression=compression) as writer:
        for start in range(0, grid.num_states, block):
            stop = start + block
            writer.write_views(start, grid.rgb[start:stop], grid.view_pose[start:stop], grid.valid[start:stop],
                               None if grid.depth is None else grid.depth[start:stop],
                               *((None, None) if grid.instance is None else
                                 (grid.instance[start:stop], grid.classes[start:stop])),
                               None if grid.appearance_values is None else grid.appearance_values[start:stop])


class GridFile:
    """A grid file open for reading: metadata and the move graph at once, the rest on demand.

    Opening checks the schema name and version and the layout (each problem names the file;
    run :func:`gridnav.data.validate.validate` for the full checks). ``rgb``, ``depth`` and
    ``shortest_path`` are h5py datasets, read only when sliced; :meth:`views` reads one
    state's K views, a single chunk read; ``instance`` and ``classes`` the label maps of a
    file with segmentation (else None), ``labels`` their table. Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, path):
        self.path = source_name(path)  # a URL stays a string
        self._remote = []
        if is_url(path):  # over HTTP(S), read lazily with range requests (gridnav.data.remote)
            self._file = open_hdf5(path, self._remote)
        else:
            problem = open_problems(self.path)
            if problem:
                raise GridFileError(self.path, problem)
            self._file = h5py.File(self.path, "r")
        try:
            with self.reading():
                problems = layout_problems(self._file)
                if problems:
                    more = (f" (and {len(problems) - 1} more; run `gridnav validate {self.path}`)"
                            if len(problems) > 1 else "")
                    raise GridFileError(self.path, problems[0] + more)
                self._read_metadata()
            problems = index_problems(self.cell, self.rotation, self.next_state)
            if problems:
                raise GridFileError(self.path, problems[0], f"run `gridnav validate {self.path}`")
        except BaseException:
            self.close()
            raise

    @contextmanager
    def reading(self):
        """Turn h5py's errors for damaged bytes (a chunk failing its checksum, a broken B-tree)
        into a :class:`GridFileError` naming this file."""

        try:
            yield
        except GridnavError:
            raise
        except READ_ERRORS as error:
            raise GridFileError(self.path, unreadable(error)) from None

    def _read_metadata(self):
        f = self._file
        self.header = header = Header.read(f)
        self.schema_version = str(f.attrs["schema_version"])
        self.created_with = str(f.attrs["created_with"])
        for name in ("env_name", "source", "grid_step_m", "provenance", "card", "camera", "noise", "cell", "rotation",
                     "pose", "next_state", "occupancy", "labels", "appearance"):
            setattr(self, name, getattr(header, name))
        self.rgb = f[layout.RGB]
        self.depth = f.get(layout.DEPTH, None)
        self.instance = f.get(layout.INSTANCE, None) if self.labels else None
        self.classes = f.get(layout.CLASS, None) if self.labels else None
        self.shortest_path = f[layout.SHORTEST_PATH]

    @property
    def num_states(self) -> int:
        return len(self.cell)

    @property
    def num_views(self) -> int:
        return self.rgb.shape[1]

    @property
    def image_size(self) -> tuple[int, int]:
        """(H, W)"""
        return tuple(self.rgb.shape[2:4])

    def views(self, state: int) -> np.ndarray:
        """(K, H, W, 3) uint8: every view of one state (one chunk read)."""
        with self.reading():
            return self.rgb[int(state)]

    def segmentation(self, state: int) -> tuple[np.ndarray, np.ndarray]:
        """(instance, classes), each (K, H, W) uint16: the label maps of one state's views
        (ids of :attr:`labels`); a file without segmentation raises GridFileError."""
        if self.instance is None:
            raise GridFileError(self.path, "has no segmentation", "render it with gridnav render-scene --segmentation")
        with self.reading():
            return self.instance[int(state)], self.classes[int(state)]

    def appearance_values(self) -> np.ndarray | None:
        """(N, K, P) float32: each view's drawn appearance (named by ``appearance.columns``),
        or None for a file rendered without ``--randomize``."""
        if self.appearance is None:
            return None
        with self.reading():
            return self._file[layout.APPEARANCE][()]

    def view_poses(self) -> np.ndarray:
        with self.reading():
            return self._file[layout.VIEW_POSE][()]

    def valid(self) -> np.ndarray:
        with self.reading():
            return self._file[layout.VALID][()]

    def distances(self) -> np.ndarray:
        """(N, N) ``graph/shortest_path``, read whole."""
        with self.reading():
            return self.shortest_path[()]

    def load(self, *, depth: bool = True, segmentation: bool = True) -> Grid:
        """Read the whole file into memory, after checking that it fits (``depth`` and
        ``segmentation``: whether to read those where the file has them)."""
        segmentation = segmentation and self.instance is not None
        names = ([layout.RGB, layout.SHORTEST_PATH] + ([layout.DEPTH] if depth and self.depth else [])
                 + ([layout.INSTANCE, layout.CLASS] if segmentation else []))
        need = sum(self._file[name].size * self._file[name].dtype.itemsize for name in names)
        available = available_memory()
        if need > 0.8 * available:
            raise GridFileError(self.path, f"loading it needs {need / 2**30:.1f} GiB of memory but only "
                                f"{available / 2**30:.1f} GiB is available",
                                "open it lazily with gridnav.dataset.GridFile instead")
        with self.reading():
            return Grid(
                env_name=self.env_name, source=self.source, grid_step_m=self.grid_step_m, cell=self.cell,
                rotation=self.rotation, pose=self.pose, next_state=self.next_state,
                shortest_path=self.shortest_path[()], rgb=self.rgb[()], view_pose=self.view_poses(),
                valid=self.valid(), camera=self.camera, noise=self.noise, provenance=self.provenance,
                depth=self.depth[()] if depth and self.depth is not None else None, occupancy=self.occupancy,
                created_with=self.created_with, schema_version=self.schema_version, card=self.card,
                instance=self.instance[()] if segmentation else None,
                classes=self.classes[()] if segmentation else None, labels=self.labels if segmentation else None,
                appearance_values=self.appearance_values(), appearance=self.appearance,
            )

    @property
    def size_bytes(self) -> int:
        """The file's size in bytes (over HTTP: as the server reports it)."""
        return self._remote[0].size if self._remote else self.path.stat().st_size

    @property
    def transferred_bytes(self) -> int | None:
        """Bytes received over HTTP so far (None for a local file)."""
        return self._remote[0].transferred if self._remote else None

    def close(self):
        """Close the file. Idempotent."""
        if getattr(self, "_file", None) is not None:
            self._file.close()
            self._file = None
        for handle in getattr(self, "_remote", ()):
            handle.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def load_grid(path, *, depth: bool = True, segmentation: bool = True) -> Grid:
    """Read a whole grid file into memory (see :meth:`GridFile.load`)."""
    with GridFile(path) as f:
        return f.load(depth=depth, segmentation=segmentation)


def available_memory() -> int:
    """Bytes of memory available to this process (MemAvailable, else free pages)."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
