"""Zhu et al. 2017's scene dumps, the HDF5 layout most target-driven navigation code reads.

Their keys: ``observation`` (N, H, W, 3) uint8, ``location`` (N, 2), ``rotation`` (N,)
degrees, ``graph`` (N, 4) next state by [forward, turn right, turn left, backward] with -1
for a blocked move, and ``shortest_path_distance`` (N, N), -1 unreachable. Extra keys such
as ``resnet_feature`` are ignored. The mapping to schema v1 is in ``data/README.md``.
"""

from pathlib import Path

import h5py
import numpy as np

from gridnav.data.dataset import GridFile, GridWriter
from gridnav.data.grid import iter_shortest_paths
from gridnav.data.hdf5 import open_problems, read_rows, storage_problems
from gridnav.data.layout import Camera, Header
from gridnav.data.schema import BACKWARD, FORWARD, HEADINGS, NUM_ROTATIONS, TURN_LEFT, TURN_RIGHT
from gridnav.errors import GridnavError
from gridnav.outputs import atomic_output, file_sha256, provenance_path, refuse_inputs

#: Zhu et al.'s action order, and the gridnav ``next_state`` column of each of their columns.
ZHU_ACTIONS = ("forward", "turn_right", "turn_left", "backward")
ZHU_COLUMNS = (FORWARD, TURN_RIGHT, TURN_LEFT, BACKWARD)
REQUIRED_KEYS = ("observation", "location", "rotation", "graph")
BLOCK = 64


def export_zhu(source, out):
    """Write the grid file ``source`` as a Zhu et al. 2017 scene dump at ``out`` (atomically).

    observation is view 0 of each state; location the nominal x, y (metres); rotation the
    gridnav rotation index × 90 (degrees counter-clockwise from +x).
    """
    refuse_inputs(out, [source])
    with GridFile(source) as grid, atomic_output(out) as tmp, h5py.File(tmp, "w") as dump:
        n = grid.num_states
        h, w = grid.image_size
        observation = dump.create_dataset("observation", shape=(n, h, w, 3), dtype=np.uint8,
                                          chunks=(1, h, w, 3), compression="gzip", compression_opts=1)
        for start in range(0, n, BLOCK):
            with grid.reading():
                block = grid.rgb[start:start + BLOCK, 0]
            observation[start:start + BLOCK] = block
        dump["location"] = grid.pose[:, :2].astype(np.float32)
        dump["rotation"] = grid.rotation.astype(np.int32) * 90
        dump["graph"] = grid.next_state[:, list(ZHU_COLUMNS)].astype(np.int32)
        distance = dump.create_dataset("shortest_path_distance", shape=(n, n), dtype=grid.shortest_path.dtype,
                                       chunks=grid.shortest_path.chunks, compression="gzip", shuffle=True)
        rows = grid.shortest_path.chunks[0] if grid.shortest_path.chunks else n
        for start in range(0, n, rows):
            with grid.reading():
                block = grid.shortest_path[start:start + rows]
            distance[start:start + rows] = block
        dump.attrs["exported_by"] = "gridnav"
        dump.attrs["env_name"] = grid.env_name
        dump.attrs["grid_step_m"] = grid.grid_step_m
        dump.attrs["actions"] = list(ZHU_ACTIONS)


def import_zhu(source, out, *, env_name: str | None = None, grid_step: float | None = None,
               source_kind: str = "sim", fovy_deg: float = float("nan"), camera_height_m: float = float("nan"),
               invocation: dict | None = None, card=None) -> dict:
    """Read a Zhu et al. 2017 scene dump into a schema v1 grid file at ``out``.

    The grid step is ``grid_step`` or, by default, the smallest spacing of the locations.
    Rotations are mapped to gridnav's by the direction their forward moves go, whatever the
    dump's angle convention; a mirrored frame (turn left going clockwise) is flipped in y.
    Shortest paths are recomputed by breadth-first search over the graph; the dump's own
    ``shortest_path_distance``, when present, is compared. Returns a summary dict.
    """
    source = Path(source)
    refuse_inputs(out, [source])
    problem = open_problems(source)
    if problem:
        raise GridnavError(f"{source}: {problem}")
    with h5py.File(source, "r") as dump:
        n = _check_dump(source, dump)
        observation = dump["observation"]
        location = dump["location"][()].astype(np.float64)
        degrees = dump["rotation"][()].astype(np.float64)
        graph = dump["graph"][()].astype(np.int64)
        if ((graph < -1) | (graph >= n)).any():
            raise GridnavError(f"{source}: graph holds indices outside -1..{n - 1}")
        next_state = np.empty_like(graph)
        next_state[:, list(ZHU_COLUMNS)] = graph

        step = grid_step or _grid_step(source, location)
        origin = location.min(axis=0)
        cell_f = (location - origin) / step
        cell = np.rint(cell_f).astype(np.int64)
        off = np.abs(cell_f - cell).max()
        if off > 0.05:
            raise GridnavError(f"{source}: locations are not on a grid of step {step:g} m (off by up to "
                               f"{off * step:.3g} m); pass the right --grid-step")
        rotation, mirrored = _rotation_index(source, degrees, cell, next_state)
        if mirrored:
            cell[:, 1] = cell[:, 1].max() - cell[:, 1]
            origin = np.array([origin[0], -location[:, 1].max()])
            rotation, _ = _rotation_index(source, degrees, cell, next_state)
        pose = np.column_stack([origin + cell * step, rotation * (np.pi / 2)]).astype(np.float32)

        mismatch = None
        if isinstance(dump.get("shortest_path_distance"), h5py.Dataset):
            theirs = dump["shortest_path_distance"]
            if theirs.shape == (n, n):
                mismatch = 0
                for states, rows in iter_shortest_paths(cell, rotation, next_state):
                    mismatch += int((read_rows(theirs, states) != rows).sum())
        h, w = observation.shape[1:3]
        provenance = {**(invocation or {}), "imported_from": provenance_path(source), "format": "zhu2017",
                      "input_sha256": file_sha256(source),
                      "grid_step_m": step, "mirrored_y": mirrored,
                      "rotation_degrees_to_index": {str(d): int(r) for d, r in
                                                    sorted(set(zip(degrees.tolist(), rotation.tolist())))}}
        camera = Camera.pinhole(w, h, fovy_deg, camera_height_m, undistorted=True)
        name = env_name or source.stem
        header = Header(env_name=name, source=source_kind, grid_step_m=step, cell=cell, rotation=rotation, pose=pose,
                        next_state=next_state, camera=camera, num_views=1, provenance=provenance, card=card)
        with GridWriter(out, header) as writer:
            for start in range(0, n, BLOCK):
                views = observation[start:start + BLOCK][:, None]
                writer.write_views(start, views, pose[start:start + len(views), None])
    return {"states": n, "grid_step_m": step, "mirrored_y": mirrored, "distance_mismatches": mismatch}


def _check_dump(source, dump) -> int:
    """The number of states of an open Zhu et al. dump, after checking its datasets' presence,
    shapes, storage and dtype (each problem names the file)."""
    missing = [key for key in REQUIRED_KEYS if not isinstance(dump.get(key), h5py.Dataset)]
    if missing:
        raise GridnavError(f"{source}: not a Zhu et al. 2017 scene dump: missing {', '.join(missing)} "
                           f"(expected {', '.join(REQUIRED_KEYS)})")
    observation = dump["observation"]
    n = observation.shape[0] if observation.ndim else 0
    shapes = {"observation": ("N", "H", "W", 3), "location": ("N", 2), "rotation": ("N",), "graph": ("N", 4)}
    for key, shape in shapes.items():
        found = dump[key].shape
        if len(found) != len(shape) or any((n if s == "N" else s) != f for s, f in zip(shape, found)
                                           if s in ("N",) or isinstance(s, int)):
            pattern = "(" + ", ".join(str(s) for s in shape) + ")"
            raise GridnavError(f"{source}: {key} has shape {found}, expected {pattern} with N = {n}")
    for key in shapes:
        unwritten = storage_problems(key, dump[key])
        if unwritten:
            raise GridnavError(f"{source}: {unwritten[0]}")
    if observation.dtype != np.uint8:
        raise GridnavError(f"{source}: observation has dtype {observation.dtype}, expected uint8")
    if n == 0:
        raise GridnavError(f"{source}: the dump has no state")
    return n


def _grid_step(source, location) -> float:
    """The smallest positive spacing between location coordinates."""
    gaps = np.concatenate([np.diff(np.unique(np.round(location[:, a], 6))) for a in (0, 1)])
    gaps = gaps[gaps > 1e-6]
    if not len(gaps):
        raise GridnavError(f"{source}: all locations coincide, so the grid step cannot be inferred; "
                           f"pass --grid-step")
    return float(gaps.min())


def _rotation_index(source, degrees, cell, next_state):
    """gridnav rotation index of each state, from the direction of its forward moves."""
    values = np.unique(degrees)
    if len(values) != NUM_ROTATIONS:
        raise GridnavError(f"{source}: rotation takes {len(values)} distinct values {values.tolist()}, "
                           f"expected {NUM_ROTATIONS} (90-degree turns)")
    index = {}
    for value in values:
        states = np.flatnonzero(degrees == value)
        delta = []
        for action, sign in ((FORWARD, 1), (BACKWARD, -1)):
            target = next_state[states, action]
            ok = target >= 0
            delta.append(sign * (cell[target[ok]] - cell[states[ok]]))
        delta = np.concatenate(delta)
        if not len(delta):
            continue
        heading = np.flatnonzero((np.round(delta.mean(axis=0)) == HEADINGS).all(axis=1))
        if len(heading) != 1 or not (delta == HEADINGS[heading[0]]).all():
            raise GridnavError(f"{source}: forward moves at rotation {value:g} do not all go one cell the same way")
        index[value] = int(heading[0])
    if not index:
        raise GridnavError(f"{source}: no forward or backward move anywhere: cannot orient the rotations")
    if len(set(index.values())) != len(index):
        raise GridnavError(f"{source}: two rotation values move the same way: {index}")
    # complete from the turns: turn_left of rotation index r is r + 1 (or r - 1 if mirrored)
    left = {}
    for value in values:
        states = np.flatnonzero(degrees == value)
        left[value] = np.unique(degrees[next_state[states, TURN_LEFT]])
        if len(left[value]) != 1:
            raise GridnavError(f"{source}: turn left from rotation {value:g} leads to several rotations")
        left[value] = float(left[value][0])
    known = next(iter(index))
    order = [known]
    while len(order) < NUM_ROTATIONS:
        order.append(left[order[-1]])
    if len(set(order)) != NUM_ROTATIONS:
        raise GridnavError(f"{source}: four turns left do not visit the four rotations")
    steps = {(index[b] - index[a]) % 4 for a, b in zip(order, order[1:] + order[:1]) if a in index and b in index}
    if steps not in (set(), {1}, {3}):
        raise GridnavError(f"{source}: turns and forward moves disagree about the rotation order")
    mirrored = steps == {3}
    turn = 3 if mirrored else 1
    for k, value in enumerate(order):
        index.setdefault(value, (index[known] + turn * k) % 4)
    return np.array([index[d] for d in degrees], dtype=np.uint8), mirrored
