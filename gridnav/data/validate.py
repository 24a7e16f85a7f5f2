"""Check a grid file against schema v1: ``validate(path)`` returns a list of problems.

Each problem is one sentence saying what was expected and what was found. The checks run
in four stages, each only when the one before found nothing, since later checks need the
earlier ones to hold: the file opens as HDF5 with a supported schema version; the layout
(keys, attributes, dtypes, shapes, fully written datasets); the content (indices in range,
turn and move consistency, nominal poses, view 0 valid, shortest paths equal to a
breadth-first search over ``next_state``); then the integrity of the bytes (every image
chunk read, so that a chunk failing its checksum is named). Optional keys are checked only when present, the
dataset card's attributes (schema 1.1) among them: with the layout, its licence's SPDX form
and its citation's BibTeX syntax.
"""

import json
import math

import h5py
import numpy as np

from gridnav.data.card import card_problems
from gridnav.data.grid import iter_shortest_paths
from gridnav.data.hdf5 import READ_ERRORS, open_problems, read_rows, storage_problems, unreadable
from gridnav.data.layout import Labels
from gridnav.data.schema import (
    ACTION_NAMES,
    APPEARANCE,
    APPEARANCE_ATTRS,
    APPEARANCE_KINDS,
    APPEARANCE_POOLS,
    BACKWARD,
    CAMERA_ATTRS,
    CLASS,
    CLASS_NAME,
    DATASETS,
    FORWARD,
    HEADINGS,
    INSTANCE,
    INSTANCE_CLASS,
    INSTANCE_NAME,
    NOISE_ATTRS,
    NOISE_MODELS,
    NUM_ROTATIONS,
    ROOT_ATTRS,
    SCHEMA,
    SCHEMA_MAJOR,
    SEGMENTATION_VERSION,
    SOURCES,
    TURN_LEFT,
    TURN_RIGHT,
    parse_version,
)
from gridnav.data.transport import is_url, open_hdf5
from gridnav.errors import one_line

#: Tolerances of the nominal-pose check: float32 positions, yaw in radians.
POSITION_TOLERANCE_M = 1e-3
YAW_TOLERANCE_RAD = 1e-3
#: How many examples a problem about many states quotes.
EXAMPLES = 3


#: What h5py raises for a file whose bytes are damaged: a chunk that fails its checksum or
#: cannot be decompressed, a B-tree or heap with the wrong signature, a missing external file.
def validate(path) -> list[str]:
    """Every problem found in the grid file at ``path`` (or an http(s) URL); an empty list
    when it is valid."""
    problem = None if is_url(path) else open_problems(path)
    if problem:
        return [problem]
    remote = []
    try:
        with open_hdf5(path, remote) as f:
            problems = layout_problems(f)
            if problems:
                return problems
            return card_problems(f.attrs) + (content_problems(f) or integrity_problems(f))
    except READ_ERRORS as error:
        return [unreadable(error)]
    finally:
        for handle in remote:
            handle.close()


def integrity_problems(f: h5py.File) -> list[str]:
    """Read every chunk of the image datasets, so that HDF5 checks each one's Fletcher-32
    checksum (or decompresses it); names the first damaged state of each dataset. A valid
    view whose bytes are all zero is reported too: it is what an unwritten or zeroed chunk
    reads as (whose Fletcher-32, zeroed with it, still matches), never a real rendering or photo."""
    problems = []
    valid = f["observations/valid"][()]
    labels = Labels.read(f) if INSTANCE in f else None
    for name in ("observations/rgb", "observations/depth", INSTANCE, CLASS):
        item = f.get(name)
        if not isinstance(item, h5py.Dataset):
            continue
        block = max(1, (64 << 20) // max(1, item.dtype.itemsize * math.prod(item.shape[1:])))
        for start in range(0, item.shape[0], block):
            try:
                data = item[start:start + block]
            except READ_ERRORS as error:
                bad = next(s for s in range(start, min(start + block, item.shape[0])) if _fails(item, s))
                text = one_line(error)[:120]
                problems.append(f"{name} of state {bad} cannot be read ({text}): the file was damaged after "
                                f"writing (a chunk failing its checksum or decompression) or a file it refers to "
                                f"is missing; write it again")
                break
            if name == "observations/rgb":
                blank = ~data.reshape(data.shape[0], data.shape[1], -1).any(axis=2) & valid[start:start + len(data)]
                if blank.any():
                    state, view = np.argwhere(blank)[0]
                    problems.append(f"{name}: {int(blank.sum())} valid views are all zero bytes (e.g. state "
                                    f"{start + state}, view {view}), as an unwritten or zeroed chunk reads: "
                                    f"write the file again")
                    break
            if name == INSTANCE:
                problem = _label_map_problem(labels, data, f[CLASS][start:start + len(data)], start)
                if problem:
                    problems.append(problem)
                    break
    return problems


def _label_map_problem(labels, instance, classes, start) -> str | None:
    """The first state of a block whose instance ids are outside the label table, or whose
    class ids are not their instances' classes."""
    outside = instance >= len(labels.instance_name)
    if outside.any():
        state = start + int(np.argwhere(outside)[0][0])
        return (f"{INSTANCE} of state {state} holds id {int(instance[outside].max())}, outside the label table "
                f"(0..{len(labels.instance_name) - 1})")
    wrong = labels.instance_class[instance] != classes
    if wrong.any():
        state = start + int(np.argwhere(wrong)[0][0])
        return (f"{CLASS} of state {state} differs from the class labels/instance_class gives its instance at "
                f"{int(wrong.sum())} pixels of the block")
    return None


def _fails(item, state) -> bool:
    try:
        item[state]
    except READ_ERRORS:
        return True
    return False


def _shown(value) -> str:
    """A value as a message shows it: as a user writes it (inf, 0.5, True, 'text', [1, 2]), not
    as numpy's repr (np.float64(inf))."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # inf, -inf, nan
    return repr(value)


def layout_problems(f: h5py.File) -> list[str]:
    """Problems with the schema version, keys, attributes, dtypes and shapes of an open file."""
    version = _version_problem(f.attrs)
    if version:
        return [version]
    problems = _root_attr_problems(f.attrs)
    dims: dict[str, int] = {}
    if isinstance(f.get("states/cell"), h5py.Dataset) and f["states/cell"].ndim >= 1:
        dims["N"] = f["states/cell"].shape[0]
    if isinstance(f.get("observations/rgb"), h5py.Dataset) and f["observations/rgb"].ndim == 5:
        dims.update(zip("KHW", f["observations/rgb"].shape[1:4]))
    for name, dtypes, shape, required in DATASETS:
        problems += _dataset_problems(f, name, dtypes, shape, required, dims)
    if dims.get("N") == 0:
        problems.append("states/cell has no state: a grid file needs at least one")
    if dims.get("K") == 0:
        problems.append("observations/rgb has no view per state: K must be at least 1")
    problems += _group_attr_problems(f, "camera", CAMERA_ATTRS)
    problems += _group_attr_problems(f, "noise", NOISE_ATTRS)
    if not problems:
        problems += _camera_problems(f["camera"].attrs, dims)
        problems += _noise_problems(f["noise"].attrs)
    if "map" in f:
        problems += _occupancy_problems(f)
    if INSTANCE in f or CLASS in f or "labels" in f:
        problems += _label_table_problems(f)
    if isinstance(f.get(APPEARANCE), h5py.Dataset) and not problems:
        problems += _appearance_problems(f)
    return problems


def _appearance_problems(f) -> list[str]:
    """The attributes of ``observations/appearance`` (schema 1.2, render-scene --randomize)."""
    item = f[APPEARANCE]
    missing = [name for name in APPEARANCE_ATTRS if name not in item.attrs]
    if missing:
        return [f"{APPEARANCE} attribute '{missing[0]}' is missing"]
    too_old = _older_than_1_2(f, APPEARANCE)
    if too_old:
        return [too_old]
    problems = []
    columns = np.atleast_1d(item.attrs["columns"])
    if len(columns) != item.shape[2]:
        problems.append(f"{APPEARANCE} has {item.shape[2]} values a view but its 'columns' attribute names "
                        f"{len(columns)}")
    kinds = [_text(k) for k in np.atleast_1d(item.attrs["kinds"])]
    if not kinds or any(k not in APPEARANCE_KINDS for k in kinds):
        problems.append(f"{APPEARANCE} kinds are {kinds}, expected some of {list(APPEARANCE_KINDS)}")
    if _text(item.attrs["pool"]) not in APPEARANCE_POOLS:
        problems.append(f"{APPEARANCE} pool is {_shown(item.attrs['pool'])}, expected one of {list(APPEARANCE_POOLS)}")
    try:
        if not isinstance(json.loads(_text(item.attrs["pool_textures"]) or ""), list):
            raise ValueError
    except ValueError:
        problems.append(f"{APPEARANCE} attribute 'pool_textures' must be a JSON list (the pool's recipes)")
    return problems


def _older_than_1_2(f, what: str) -> str | None:
    """The problem of a file holding ``what``, which schema 1.2 introduced, with an older version."""
    version = _text(f.attrs["schema_version"])
    if parse_version(version) < SEGMENTATION_VERSION:
        return f"schema_version is {version} but the file has {what}, which schema " \
               f"{'.'.join(map(str, SEGMENTATION_VERSION))} introduced"
    return None


def _label_table_problems(f) -> list[str]:
    """A file with segmentation (schema 1.2) has both label maps and the ``labels/`` table."""
    parts = (INSTANCE, CLASS, INSTANCE_NAME, INSTANCE_CLASS, CLASS_NAME)
    present = [name for name in parts if isinstance(f.get(name), h5py.Dataset)]
    missing = [name for name in parts if name not in present]
    if missing:
        return [f"a file with segmentation has {', '.join(present) or 'a labels group'} but lacks "
                f"{', '.join(missing)} (segmentation is the two label maps and the label table together)"]
    too_old = _older_than_1_2(f, "segmentation")
    if too_old:
        return [too_old]
    problems = []
    for name in (INSTANCE_NAME, CLASS_NAME):
        if f[name].ndim != 1 or not h5py.check_string_dtype(f[name].dtype):
            problems.append(f"{name} is {f[name].shape} {f[name].dtype}, expected (n,) UTF-8 strings")
    if f[INSTANCE_CLASS].ndim != 1 or f[INSTANCE_CLASS].dtype != np.uint16:
        item = f[INSTANCE_CLASS]
        problems.append(f"{INSTANCE_CLASS} is {item.shape} {item.dtype}, expected (I,) uint16")
    return problems or Labels.read(f).problems()


def _version_problem(attrs) -> str | None:
    schema = _text(attrs.get("schema"))
    if schema is None:
        return f"no 'schema' attribute: not a gridnav grid file (expected schema = {SCHEMA!r})"
    if schema != SCHEMA:
        return f"schema is {schema!r}, expected {SCHEMA!r}: not a gridnav grid file"
    version = _text(attrs.get("schema_version"))
    try:
        major, _ = parse_version(version)
    except (TypeError, ValueError):
        return f"schema_version is {version!r}, expected 'MAJOR.MINOR' such as '1.0'"
    if major != SCHEMA_MAJOR:
        newer = "newer than" if major > SCHEMA_MAJOR else "older than"
        return (f"schema_version {version} is {newer} what this gridnav reads ({SCHEMA_MAJOR}.x); "
                f"use a gridnav release that reads version {major}.x")
    return None


def _root_attr_problems(attrs) -> list[str]:
    problems = [f"root attribute '{name}' is missing" for name in ROOT_ATTRS if name not in attrs]
    if "env_name" in attrs and not _text(attrs["env_name"]):
        problems.append("env_name must be a non-empty string")
    if "source" in attrs and _text(attrs["source"]) not in SOURCES:
        problems.append(f"source is {_text(attrs['source'])!r}, expected one of {list(SOURCES)}")
    if "grid_step_m" in attrs and not (0 < (_number(attrs["grid_step_m"]) or 0) < math.inf):
        problems.append(f"grid_step_m is {_shown(attrs['grid_step_m'])}, expected a finite number > 0 (metres)")
    if "num_rotations" in attrs and _number(attrs["num_rotations"]) != NUM_ROTATIONS:
        problems.append(f"num_rotations is {_shown(attrs['num_rotations'])}, expected {NUM_ROTATIONS}")
    if "action_names" in attrs:
        names = [_text(v) for v in np.atleast_1d(attrs["action_names"])]
        if names != list(ACTION_NAMES):
            problems.append(f"action_names is {names}, expected {list(ACTION_NAMES)}")
    if "provenance" in attrs:
        try:
            if not isinstance(json.loads(_text(attrs["provenance"]) or ""), dict):
                problems.append("provenance must be a JSON object")
        except ValueError:
            problems.append("provenance is not valid JSON (expected a JSON object as a string)")
    return problems


def _dataset_problems(f, name, dtypes, shape, required, dims) -> list[str]:
    item = f.get(name)
    if item is None:
        return [f"dataset '{name}' is missing"] if required else []
    if not isinstance(item, h5py.Dataset):
        return [f"'{name}' is a group, expected a dataset"]
    problems = []
    if item.dtype.name not in dtypes:
        problems.append(f"{name} has dtype {item.dtype}, expected {' or '.join(dtypes)}")
    expected = tuple(dims.get(s, s) if isinstance(s, str) else s for s in shape)
    pattern = "(" + ", ".join(str(s) for s in shape) + ")"
    if item.ndim != len(shape) or any(isinstance(e, int) and e != found for e, found in zip(expected, item.shape)):
        known = tuple(e if isinstance(e, int) else "?" for e in expected)
        problems.append(f"{name} has shape {item.shape}, expected {pattern} = {known}")
    elif not problems:
        problems += storage_problems(name, item)
    return problems


def _group_attr_problems(f, group, names) -> list[str]:
    if not isinstance(f.get(group), h5py.Group):
        return [f"group '{group}' is missing"]
    return [f"{group} attribute '{name}' is missing" for name in names if name not in f[group].attrs]


def _camera_problems(attrs, dims) -> list[str]:
    problems = []
    for name, dim, side in (("width", "W", "wide"), ("height", "H", "high")):
        if dim in dims and _number(attrs[name]) != dims[dim]:
            problems.append(f"camera {name} is {_shown(attrs[name])} but the images are {dims[dim]} pixels {side}")
    if np.shape(attrs["intrinsics"]) != (3, 3):
        problems.append(f"camera intrinsics has shape {np.shape(attrs['intrinsics'])}, expected (3, 3)")
    for name in ("fovy_deg", "height_m"):
        if _number(attrs[name]) is None:
            problems.append(f"camera {name} is {_shown(attrs[name])}, expected a number (NaN when unknown)")
    if not isinstance(attrs["undistorted"], (bool, np.bool_)):
        problems.append(f"camera undistorted is {_shown(attrs['undistorted'])}, expected a boolean")
    return problems


def _noise_problems(attrs) -> list[str]:
    problems = []
    if _text(attrs["model"]) not in NOISE_MODELS:
        problems.append(f"noise model is {_text(attrs['model'])!r}, expected one of {list(NOISE_MODELS)}")
    for name in ("ratio", "yaw_deg"):
        value = _number(attrs[name])
        if value is None or not 0 <= value < math.inf:
            problems.append(f"noise {name} is {_shown(attrs[name])}, expected a finite number >= 0")
    if not isinstance(attrs["seed"], (int, np.integer)):
        problems.append(f"noise seed is {_shown(attrs['seed'])}, expected an integer")
    return problems


def _occupancy_problems(f) -> list[str]:
    occ = f.get("map/occupancy")
    if not isinstance(occ, h5py.Dataset):
        return ["group 'map' has no dataset 'occupancy' (map/occupancy is optional: remove the group or add it)"]
    problems = []
    if occ.ndim != 2 or occ.dtype != np.uint8:
        problems.append(f"map/occupancy is {occ.shape} {occ.dtype}, expected (rows, cols) uint8")
    if np.shape(occ.attrs.get("origin")) != (2,):
        problems.append("map/occupancy attribute 'origin' must be (x, y) in metres")
    if not 0 < (_number(occ.attrs.get("resolution")) or 0) < math.inf:
        problems.append("map/occupancy attribute 'resolution' must be a finite number > 0 (metres per pixel)")
    elif np.shape(occ.attrs.get("origin")) == (2,) and not np.isfinite(occ.attrs["origin"]).all():
        problems.append("map/occupancy attribute 'origin' must be finite")
    return problems or storage_problems("map/occupancy", occ)


def content_problems(f: h5py.File) -> list[str]:
    """Problems with the values of a file whose layout is right."""
    cell = f["states/cell"][()]
    rotation = f["states/rotation"][()]
    pose = f["states/pose"][()]
    nxt = f["graph/next_state"][()]
    problems = index_problems(cell, rotation, nxt)
    if problems:
        return problems  # the checks below index with these values
    r = rotation.astype(np.int64)
    problems += _turn_problems(cell, r, nxt)
    problems += _move_problems(cell, r, nxt)
    problems += _pose_problems(f, cell, r, pose)
    valid = f["observations/valid"][()]
    bad = np.flatnonzero(~valid[:, 0])
    if len(bad):
        problems.append(f"view 0 must be valid for every state; it is not for {len(bad)} states{_at(bad)}")
    view_pose = f["observations/pose"][()]
    bad = np.flatnonzero(~np.isfinite(view_pose).all(axis=2)[valid])
    if len(bad):
        problems.append(f"observations/pose must be finite for every valid view; {len(bad)} are not")
    if APPEARANCE in f:
        bad = np.flatnonzero(~np.isfinite(f[APPEARANCE][()]).all(axis=2)[valid])
        if len(bad):
            problems.append(f"{APPEARANCE} must be finite for every valid view; {len(bad)} are not")
    if not problems:
        problems += _distance_problems(f, cell, rotation, nxt)
    return problems


def index_problems(cell, rotation, nxt) -> list[str]:
    """Values every reader indexes with: rotations, next-state indices, unique states."""
    n = len(cell)
    problems = []
    bad = np.flatnonzero(rotation >= NUM_ROTATIONS)
    if len(bad):
        problems.append(f"states/rotation must be in 0..3; {len(bad)} states are not{_at(bad, rotation[bad])}")
    bad = np.flatnonzero((nxt < -1) | (nxt >= n))
    if len(bad):
        problems.append(f"graph/next_state must hold -1 or a state in 0..{n - 1}; "
                        f"{len(bad)} entries do not{_at(np.unravel_index(bad, nxt.shape)[0], nxt.reshape(-1)[bad])}")
    keys = np.unique(np.column_stack([cell, rotation]), axis=0)
    if len(keys) != n:
        problems.append(f"(cell, rotation) must be unique; {n - len(keys)} states repeat another")
    return problems


def _turn_problems(cell, r, nxt) -> list[str]:
    problems = []
    for action, name in ((TURN_LEFT, "turn_left"), (TURN_RIGHT, "turn_right")):
        blocked = np.flatnonzero(nxt[:, action] < 0)
        if len(blocked):
            problems.append(f"{name} is blocked (-1) at {len(blocked)} states{_at(blocked)}; turns always succeed")
    if problems:
        return problems
    states = np.arange(len(r))
    back = np.flatnonzero(nxt[nxt[:, TURN_LEFT], TURN_RIGHT] != states)
    if len(back):
        problems.append(f"turn_left then turn_right must return to the same state; "
                        f"{len(back)} states do not{_at(back)}")
    s = states
    for _ in range(NUM_ROTATIONS):
        s = nxt[s, TURN_LEFT]
    loop = np.flatnonzero(s != states)
    if len(loop):
        problems.append(f"four turn_left must return to the start; {len(loop)} states do not{_at(loop)}")
    if problems:
        return problems
    for action, step, name in ((TURN_LEFT, 1, "turn_left"), (TURN_RIGHT, -1, "turn_right")):
        target = nxt[:, action]
        wrong = np.flatnonzero((cell[target] != cell).any(axis=1) | ((r[target] - r) % 4 != step % 4))
        if len(wrong):
            problems.append(f"{name} must keep the cell and turn the rotation by {step:+d} (counter-clockwise "
                            f"positive); {len(wrong)} states do not{_at(wrong)}")
    return problems


def _move_problems(cell, r, nxt) -> list[str]:
    problems = []
    for action, sign, name in ((FORWARD, 1, "forward"), (BACKWARD, -1, "backward")):
        target = nxt[:, action]
        ok = np.flatnonzero(target >= 0)
        moved = cell[target[ok]].astype(np.int64) - cell[ok]
        wrong = ok[(moved != sign * HEADINGS[r[ok]]).any(axis=1) | (r[target[ok]] != r[ok])]
        if len(wrong):
            side = "ahead of" if sign > 0 else "behind"
            problems.append(f"{name} must lead to the cell {side} the state, same rotation; "
                            f"{len(wrong)} states do not{_at(wrong, target[wrong])}")
    if problems:
        return problems
    for first, second, name in ((FORWARD, BACKWARD, "forward then backward"),
                                (BACKWARD, FORWARD, "backward then forward")):
        target = nxt[:, first]
        ok = np.flatnonzero(target >= 0)
        undo = nxt[target[ok], second]
        wrong = ok[(undo >= 0) & (undo != ok)]
        if len(wrong):
            problems.append(f"{name} must return to the same state where both moves are allowed; "
                            f"{len(wrong)} states do not{_at(wrong)}")
    return problems


def _pose_problems(f, cell, r, pose) -> list[str]:
    problems = []
    if not np.isfinite(pose).all():
        return ["states/pose must be finite"]
    step = float(f.attrs["grid_step_m"])
    offset = pose[:, :2].astype(np.float64) - cell * step
    drift = np.abs(offset - offset[0]).max(axis=1)
    bad = np.flatnonzero(drift > POSITION_TOLERANCE_M)
    if len(bad):
        problems.append(f"states/pose x, y must be origin + cell * grid_step_m ({step} m); {len(bad)} states are "
                        f"off by more than {POSITION_TOLERANCE_M} m{_at(bad, drift[bad].round(4))}")
    error = np.angle(np.exp(1j * (pose[:, 2] - r * (np.pi / 2))))
    bad = np.flatnonzero(np.abs(error) > YAW_TOLERANCE_RAD)
    if len(bad):
        problems.append(f"states/pose yaw must be rotation * 90 degrees (0 faces +x, counter-clockwise); "
                        f"{len(bad)} states are not{_at(bad, np.degrees(pose[bad, 2]).round(2))}")
    return problems


def _distance_problems(f, cell, rotation, nxt) -> list[str]:
    stored = f["graph/shortest_path"]
    n = len(cell)
    diagonal = []
    wrong, first = 0, None
    for states, expected in iter_shortest_paths(cell, rotation, nxt):
        found = read_rows(stored, states)
        diagonal.append(found[np.arange(len(states)), states])
        mismatch = found != expected
        mismatch[np.arange(len(states)), states] = False  # reported as a problem of its own
        if mismatch.any():
            wrong += int(mismatch.sum())
            if first is None:
                i, j = np.argwhere(mismatch)[0]
                first = (int(states[i]), int(j), int(expected[i, j]), int(found[i, j]))
    problems = []
    diagonal = np.concatenate(diagonal) if diagonal else np.zeros(0)
    bad = np.flatnonzero(diagonal != 0)
    if len(bad):
        problems.append(f"graph/shortest_path must be 0 on the diagonal; {len(bad)} entries are not{_at(bad)}")
    if wrong:
        i, j, expected, found = first
        problems.append(f"graph/shortest_path must equal a breadth-first search over graph/next_state "
                        f"(-1 unreachable); {wrong} of {n * n} entries differ, e.g. [{i}, {j}]: expected "
                        f"{expected}, found {found}")
    return problems


def _at(states, values=None) -> str:
    """' (e.g. state 3, state 7)': the first few offending states, with values if given."""
    states = np.asarray(states)[:EXAMPLES]
    if values is None:
        items = [f"state {int(s)}" for s in states]
    else:
        items = [f"state {int(s)}: {v}" for s, v in zip(states, np.asarray(values)[:EXAMPLES])]
    return " (e.g. " + ", ".join(items) + ")"


def _text(value) -> str | None:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, (str, np.str_)):
        return str(value)
    return None


def _number(value) -> float | None:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    return float(value)
