"""Kulhánek et al. 2021's compiled grid datasets (github: jkulhanek/robot-visual-navigation):
real TurtleBot photos on a grid, the data behind their real-world experiments.

Their layout (``scripts/compile_grid_dataset.py``, read by
``python/environment/image_collection_environment.py``):

- ``grid`` (X, Y, 4, S) int32: for cell (x, y) and heading r, the indices of up to S images
  taken there, nearest to the cell centre first; -1 pads;
- ``positions`` (M, ≥ 3) float32: each image's x, y (metres) and yaw (radians) first;
- ``{H}x{W}/images`` (M, H, W, 3) uint8 and ``{H}x{W}/depths`` (M, H, W) uint16; or
  ``augmented_images`` (M, R, H, W, 3) and ``augmented_depths`` (M, R, H, W), R augmented
  renderings of each image.

Their conventions, mapped to gridnav's (``data/README.md``): heading r faces +x, +y, -x, -y
for r = 0..3 and "left" is r + 1, which is gridnav's rotation index and turn as they are; the
action order forward, backward, left, right is gridnav's. A cell is kept when every heading
has at least one image (as their environment does); forward and backward move to the
neighbouring cell along the heading when it is kept, with no walls (their rule), so the move
graph is :func:`gridnav.data.grid.build_grid` of the kept cells; the largest connected part is kept
(their environment would sample targets in a disconnected part that cannot be reached). K is
the most images any state has (times the renderings taken, with augmented images) and
``observations/valid`` marks the rest; view 0 is the image nearest the cell centre. Their goal
test (within one cell, the same heading) is looser than gridnav's (the target state itself).
Depth, with ``depth=True``, is their uint16 times ``depth_scale`` (metres per unit: 0.001,
the millimetres of a 16-bit depth PNG, unless told otherwise). The grid step and origin are
taken from the images' positions (their datasets use 0.2 m).
"""

import math
from pathlib import Path

import h5py
import numpy as np

from gridnav.data.dataset import GridWriter
from gridnav.data.grid import build_grid
from gridnav.data.hdf5 import READ_ERRORS, open_problems, unreadable
from gridnav.data.layout import Camera, Header, Noise
from gridnav.errors import GridnavError
from gridnav.outputs import check_output, file_sha256, provenance_path, refuse_inputs

IMAGE_SETS = ("images", "augmented_images")
DEPTH_OF = {"images": "depths", "augmented_images": "augmented_depths"}


def import_kulhanek(source, out, *, size: str | None = None, images: str = "images", renders: int = 1,
                    depth: bool = False, depth_scale: float = 0.001, grid_step: float | None = None,
                    env_name: str | None = None, fovy_deg: float = float("nan"),
                    camera_height_m: float = float("nan"), invocation: dict | None = None, card=None) -> dict:
    """Convert a compiled dataset of Kulhánek et al. 2021 at ``source`` into a grid file at
    ``out`` (see the module docstring); returns a summary."""
    source = Path(source)
    refuse_inputs(out, [source])
    check_output(out)
    if images not in IMAGE_SETS:
        raise GridnavError(f"--images must be one of {', '.join(IMAGE_SETS)}, got {images!r}")
    if not (math.isfinite(depth_scale) and depth_scale > 0):
        raise GridnavError(f"--depth-scale must be a finite number > 0, got {depth_scale}")
    problem = open_problems(source)
    if problem:
        raise GridnavError(f"{source}: {problem}")
    try:
        with h5py.File(source, "r") as f:
            return _convert(f, source, out, size, images, renders, depth, depth_scale, grid_step, env_name,
                            fovy_deg, camera_height_m, invocation, card)
    except MemoryError:
        raise GridnavError(f"{source}: out of memory while converting it: its grid or images are larger than this "
                           f"machine can hold at once; import one --size group, fewer --renders, or on a larger "
                           f"machine (nothing was written)") from None
    except READ_ERRORS as error:
        if isinstance(error, GridnavError):
            raise
        raise GridnavError(f"{source}: {unreadable(error)}") from None


def _dataset(f, source, key, ndim, dtype_kind):
    item = f.get(key)
    if not isinstance(item, h5py.Dataset):
        raise GridnavError(f"{source}: not a compiled dataset of Kulhánek et al.: '{key}' is missing (expected grid, "
                           f"positions and HxW/images, as scripts/compile_grid_dataset.py writes)")
    if item.ndim != ndim or item.dtype.kind not in dtype_kind:
        raise GridnavError(f"{source}: {key} has shape {item.shape} and dtype {item.dtype}, expected {ndim} "
                           f"dimensions of {'integers' if 'i' in dtype_kind else 'numbers'}")
    return item


def _datasets(f, source, size, images, renders, depth):
    """(grid, positions, pictures, depths or None, size) of an open compiled dataset, each
    checked against the others (each problem names the file)."""
    groups = sorted(name for name, item in f.items() if isinstance(item, h5py.Group) and "x" in name)
    if size is None:
        if len(groups) != 1:
            raise GridnavError(f"{source}: holds image sizes {', '.join(groups) or 'none'}; pick one with --size HxW"
                               if groups else f"{source}: not a compiled dataset of Kulhánek et al.: no HxW group "
                                              f"of images")
        size = groups[0]
    if size not in groups:
        raise GridnavError(f"{source}: has no image size {size} (it holds {', '.join(groups) or 'none'})")
    grid = _dataset(f, source, "grid", 4, "iu")[()].astype(np.int64)
    positions = _dataset(f, source, "positions", 2, "fiu")[()].astype(np.float64)
    pictures = _dataset(f, source, f"{size}/{images}", 4 if images == "images" else 5, "u")
    depths = _dataset(f, source, f"{size}/{DEPTH_OF[images]}", 3 if images == "images" else 4, "u") if depth else None
    m = len(pictures)
    if grid.shape[2] != 4:
        raise GridnavError(f"{source}: grid has shape {grid.shape}, expected (X, Y, 4, S): four headings")
    if positions.shape[1] < 3 or len(positions) != m:
        raise GridnavError(f"{source}: positions has shape {positions.shape}, expected ({m}, 3 or more) for the "
                           f"{m} images")
    if ((grid < -1) | (grid >= m)).any():
        bad = np.argwhere((grid < -1) | (grid >= m))[0]
        raise GridnavError(f"{source}: grid{tuple(int(v) for v in bad)} = {grid[tuple(bad)]} is not an image index "
                           f"(-1 or 0..{m - 1})")
    if pictures.shape[-1] != 3 or pictures.dtype != np.uint8:
        raise GridnavError(f"{source}: {size}/{images} has shape {pictures.shape} {pictures.dtype}, expected RGB uint8")
    if depths is not None and depths.shape[:len(pictures.shape) - 1] != pictures.shape[:-1]:
        raise GridnavError(f"{source}: {size}/{DEPTH_OF[images]} has shape {depths.shape}, which does not match the "
                           f"images' {pictures.shape}")
    available = 1 if images == "images" else pictures.shape[1]
    if not 1 <= renders <= available:
        raise GridnavError(f"--renders {renders}: {size}/{images} has {available} renderings of each image")
    return grid, positions, pictures, depths, size


def _convert(f, source, out, size, images, renders, depth, depth_scale, grid_step, env_name, fovy_deg,
             camera_height_m, invocation, card):
    grid, positions, pictures, depths, size = _datasets(f, source, size, images, renders, depth)
    shots = grid >= 0
    kept = shots.any(axis=3).all(axis=2)  # every heading has an image
    if not kept.any():
        raise GridnavError(f"{source}: no cell has images at all four headings, so no state can be made")
    graph = build_grid(kept)
    cell, rotation = graph.cell, graph.rotation
    used = grid[cell[:, 0], cell[:, 1], rotation]  # (N, S) image indices, -1 padding
    located = positions[used[used >= 0], :3]
    if not np.isfinite(located).all():
        raise GridnavError(f"{source}: positions of some gridded images are not finite")
    step = grid_step or _step(source, grid, positions)
    images_cells = np.repeat(cell, (used >= 0).sum(axis=1), axis=0)
    origin = np.median(located[:, :2] - images_cells * step, axis=0)
    pose = np.column_stack([origin + cell * step, rotation * (np.pi / 2)]).astype(np.float32)
    k_shots = int((used >= 0).sum(axis=1).max())
    k = k_shots * renders
    h, w = pictures.shape[-3:-1]
    n = len(cell)
    provenance = {**(invocation or {}), "imported_from": provenance_path(source), "format": "kulhanek2021",
                  "input_sha256": file_sha256(source), "image_set": f"{size}/{images}", "renders": renders,
                  "grid_step_m": step, "origin": origin.tolist(),
                  "cells_in_file": int(shots.any(axis=(2, 3)).sum()), "cells_kept": len(np.unique(cell, axis=0)),
                  "cells_without_every_heading": int((shots.any(axis=(2, 3)) & ~kept).sum())}
    camera = Camera.pinhole(w, h, fovy_deg, camera_height_m, undistorted=False)
    header = Header(env_name=env_name or source.stem.removesuffix("_compiled"), source="real", grid_step_m=step,
                    cell=cell, rotation=rotation, pose=pose, next_state=graph.next_state, camera=camera, num_views=k,
                    noise=Noise("none"), provenance=provenance, depth=depth, card=card)
    with GridWriter(out, header) as writer:
        for start in range(0, n, 32):
            block = used[start:start + 32]
            rgb = np.zeros((len(block), k, h, w, 3), np.uint8)
            view_pose = np.zeros((len(block), k, 3), np.float32)
            valid = np.zeros((len(block), k), bool)
            depth_block = np.zeros((len(block), k, h, w), np.float32) if depth else None
            for b, indices in enumerate(block):
                for shot, index in enumerate(indices[indices >= 0]):
                    for r in range(renders):
                        view = shot * renders + r
                        rgb[b, view] = pictures[index] if images == "images" else pictures[index, r]
                        if depth:
                            raw = depths[index] if images == "images" else depths[index, r]
                            depth_block[b, view] = raw.astype(np.float32) * depth_scale
                        view_pose[b, view] = positions[index, :3]
                        valid[b, view] = True
            view_pose[~valid] = pose[start:start + len(block)][np.nonzero(~valid)[0]]
            writer.write_views(start, rgb, view_pose, valid, depth_block)
    return {"states": n, "views": k, "images": int((used >= 0).sum()), "grid_step_m": step,
            "dropped_cells": provenance["cells_without_every_heading"]}


def _step(source, grid, positions) -> float:
    """The grid step: the least-squares slope of image position against cell index."""
    where = np.argwhere(grid >= 0)
    if len(np.unique(where[:, 0])) < 2 and len(np.unique(where[:, 1])) < 2:
        raise GridnavError(f"{source}: every image is in one cell, so the grid step cannot be measured; pass "
                           f"--grid-step")
    xy = positions[grid[tuple(where.T)], :2]
    steps = []
    for axis in (0, 1):
        index = where[:, axis].astype(np.float64)
        if np.ptp(index) > 0:
            slope = np.polyfit(index, xy[:, axis], 1)[0]
            steps.append(slope)
    step = float(np.mean(steps))
    if not (math.isfinite(step) and step > 0):
        raise GridnavError(f"{source}: the images' positions do not grow with their cell index (step {step:g} m); "
                           f"pass --grid-step")
    return round(step, 4)
