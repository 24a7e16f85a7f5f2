"""``gridnav render-scene`` and ``gridnav merge``: a MuJoCo scene into a grid environment file.

The pipeline: free cells and clear moves from the scene's collision geometry
(:mod:`gridnav.sim.scene`), the grid and its shortest paths (:mod:`gridnav.data.grid`), K views of
every state (view 0 at the nominal pose, views 1..K-1 at noisy poses), written atomically
(:mod:`gridnav.data.dataset`).

Noise: view k ≥ 1 of a state is at the nominal x, y plus offsets drawn independently per
axis from N(0, (α·ρ)²) (``gaussian``, as in the paper) or U(−α·ρ, α·ρ) (``uniform``, as in
its robustness experiment), and the nominal yaw plus an offset from N(0, yaw²) or U(−yaw, yaw)
degrees. The draws of a state come from a generator seeded with ``(seed, state)``, so the
same seed gives the same file whatever the number of workers or shards.

Shards: ``--shard I/N`` renders the I-th of N contiguous ranges of states into a *part* file
(schema ``gridnav.grid.part``: the header of the final file and the views of its range);
``gridnav merge`` checks that the parts come from the same scene and options, that they
cover every state exactly once, and writes the grid file.
"""

import json
import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gridnav.data.card import Card
from gridnav.errors import GridnavError
from gridnav.robot import (
    DEFAULT_CAMERA_HEIGHT_M,
)
from gridnav.sim.config import RenderConfig
from gridnav.sim.render import SHADOW_SIZE

PART_SCHEMA = "gridnav.grid.part"
#: States per task sent to a worker process.
TASK_STATES = 8


@dataclass
class Plan:
    """Everything about the file but its views: identical in every shard."""

    env_name: str
    grid_step_m: float
    cell: np.ndarray
    rotation: np.ndarray
    pose: np.ndarray
    next_state: np.ndarray
    view_pose: np.ndarray          # (N, K, 3)
    camera_height_m: float
    provenance: dict = field(default_factory=dict)

    @property
    def num_states(self) -> int:
        return len(self.cell)


def plan_scene(config: RenderConfig, backend: str) -> Plan:
    """Free space, grid, poses and view poses of the scene (no rendering)."""
    import mujoco

    from gridnav import __version__
    from gridnav.data.grid import build_grid, nominal_poses
    from gridnav.outputs import file_sha256, provenance_path
    from gridnav.sim.scene import MUJOCO_WARNINGS, first_number, load_model, scene_grid, scene_numeric

    scene = Path(config.scene)
    MUJOCO_WARNINGS.clear()  # this scene's own
    model = load_model(scene)
    found = scene_grid(scene, grid_step=config.grid_step, robot_radius=config.robot_radius,
                       robot_height=config.robot_height, floor_geom=config.floor_geom,
                       max_states=config.max_states)
    graph = build_grid(found.free, blocked=found.blocked)
    step = found.grid_step_m
    height = (config.camera_height or first_number(scene_numeric(model, "gridnav_camera_height"))
              or DEFAULT_CAMERA_HEIGHT_M)
    pose = nominal_poses(graph.cell, graph.rotation, step, found.origin)
    view_pose = noisy_view_poses(pose, config.samples, config.noise, step * config.noise_ratio,
                                 config.yaw_noise, config.seed)
    options = asdict(config)
    options.pop("output")
    options.pop("shard")
    options.pop("workers")  # neither changes the file's content
    options.pop("max_states")
    options["scene"] = provenance_path(options["scene"])
    provenance = {
        "command": "gridnav render-scene", "options": options, "gridnav": __version__,
        "scene_file": provenance_path(scene), "scene_sha256": file_sha256(scene), "mujoco": mujoco.__version__,
        "gl_backend": backend, "grid_step_m": step, "grid_origin": list(found.origin),
        "floor_geom": found.floor_geom, "free_cells": int(found.free.sum()),
        "blocked_moves": len(found.blocked), "cells_not_connected": graph.dropped_cells,
        "camera_height_m": height, "shadow_size": SHADOW_SIZE if config.shadows else 0,
        "mujoco_warnings": sorted(set(MUJOCO_WARNINGS)),
    }
    return Plan(env_name=config.env_name or scene.stem, grid_step_m=step, cell=graph.cell,
                rotation=graph.rotation, pose=pose, next_state=graph.next_state, view_pose=view_pose,
                camera_height_m=float(height), provenance=provenance)


def noisy_view_poses(pose: np.ndarray, samples: int, model: str, scale_m: float, yaw_deg: float,
                     seed: int) -> np.ndarray:
    """(N, K, 3) float32 view poses: view 0 nominal, the others perturbed (see the module docstring)."""
    n = len(pose)
    out = np.repeat(pose[:, None].astype(np.float64), samples, axis=1)
    if samples == 1 or model == "none":
        return out.astype(np.float32)
    for state in range(n):
        rng = np.random.default_rng([seed, state])
        if model == "gaussian":
            offset = rng.normal(0.0, 1.0, (samples - 1, 3))
        else:
            offset = rng.uniform(-1.0, 1.0, (samples - 1, 3))
        out[state, 1:, :2] += offset[:, :2] * scale_m
        out[state, 1:, 2] += np.radians(offset[:, 2] * yaw_deg)
    return out.astype(np.float32)


class _StateRenderer:
    """Renders all K views (and depth) of given states; one per process."""

    def __init__(self, scene, width, height, fovy, shadows, depth, camera_height):
        from gridnav.sim.render import ViewRenderer
        from gridnav.sim.scene import load_model

        self.renderer = ViewRenderer(load_model(scene), width, height, fovy, shadows=shadows)
        self.size = (height, width)
        self.depth = depth
        self.camera_height = camera_height

    def __call__(self, view_pose: np.ndarray):
        """view_pose : (B, K, 3) -> rgb (B, K, H, W, 3) uint8, depth (B, K, H, W) float32 or None."""
        h = self.camera_height
        rgb = np.empty(view_pose.shape[:2] + self.size + (3,), dtype=np.uint8)
        for b, k in np.ndindex(*view_pose.shape[:2]):
            self.renderer.render(*view_pose[b, k], h, out=rgb[b, k])
        depth = None
        if self.depth:
            depth = np.empty(view_pose.shape[:2] + self.size, dtype=np.float32)
            for b, k in np.ndindex(*view_pose.shape[:2]):
                self.renderer.render_depth(*view_pose[b, k], h, out=depth[b, k])
        return rgb, depth


_worker: _StateRenderer | None = None


def _start_worker(backend, parent, *args):
    import os
    import signal
    import threading

    from gridnav.sim.render import select_gl

    # the parent handles Ctrl-C for the pool; a worker whose parent died stops by itself
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    # one software-GL thread per worker process: the workers already fill the cores
    os.environ.setdefault("LP_NUM_THREADS", "1")
    select_gl(backend)
    global _worker
    _worker = _StateRenderer(*args)


def _exit_with_parent(parent: int, period: float = 0.5):
    """End this worker process once its parent is gone (re-parented: the parent was killed)."""
    import os

    while os.getppid() == parent:
        time.sleep(period)
    os._exit(1)


def _render_task(start, view_pose):
    return start, _worker(view_pose)


def _rendered_blocks(config: RenderConfig, plan: Plan, backend: str, start: int, stop: int):
    """Yield ``(first_state, rgb, depth)`` for states ``start .. stop - 1``, in order."""
    args = (config.scene, config.width, config.height, config.fovy, config.shadows, config.depth,
            plan.camera_height_m)
    if config.workers == 1:
        render = _StateRenderer(*args)
        try:
            for first in range(start, stop, TASK_STATES):
                rgb, depth = render(plan.view_pose[first:min(first + TASK_STATES, stop)])
                yield first, rgb, depth
        finally:
            render.renderer.close()
        return
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor

    # spawned workers: each creates its own GL context; a bounded window keeps memory flat
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(config.workers, mp_context=context, initializer=_start_worker,
                               initargs=(backend, os.getpid()) + args)
    try:
        pending = deque()
        for first in range(start, stop, TASK_STATES):
            last = min(first + TASK_STATES, stop)
            pending.append(pool.submit(_render_task, first, plan.view_pose[first:last]))
            if len(pending) >= 3 * config.workers:
                first_done, (rgb, depth) = pending.popleft().result()
                yield first_done, rgb, depth
        while pending:
            first_done, (rgb, depth) = pending.popleft().result()
            yield first_done, rgb, depth
    except BaseException:  # an error or a signal: drop the queued work, let the running tasks end (a second)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def render_scene(config: RenderConfig, *, progress: bool | None = None, echo=print, card=None) -> dict:
    """Render the scene into a grid file (or a part file with ``config.shard``), with the
    dataset card ``card`` (a :class:`gridnav.data.annotate.Card`); returns a summary."""
    from tqdm import tqdm

    from gridnav.data.dataset import Camera, Noise
    from gridnav.outputs import check_output, refuse_inputs
    from gridnav.sim.render import select_gl

    config.check()
    card = (card or Card()).checked(str(config.output))
    refuse_inputs(config.output, [config.scene])
    check_output(config.output)
    backend = select_gl(config.gl)
    started = time.perf_counter()
    plan = plan_scene(config, backend)
    n, k = plan.num_states, config.samples
    start, stop = (0, n) if config.shard is None else _shard_range(n, *config.shard)
    camera = Camera.pinhole(config.width, config.height, config.fovy, plan.camera_height_m)
    noise = Noise(config.noise if k > 1 else "none", config.noise_ratio, config.yaw_noise, config.seed)
    writer = (_open_part(config, plan, camera, noise, start, stop, card) if config.shard is not None
              else _open_grid(config, plan, camera, noise, card))
    bar = tqdm(total=(stop - start) * k, unit="view", desc=plan.env_name, file=sys.stderr, dynamic_ncols=True,
               disable=None if progress is None else not progress)  # None: only on a terminal
    blocks = _rendered_blocks(config, plan, backend, start, stop)
    with writer:
        try:
            for first, rgb, depth in blocks:
                offset = first - start if config.shard is not None else first  # a part file starts at 0
                writer.write_views(offset, rgb, plan.view_pose[first:first + len(rgb)], None, depth)
                bar.update(rgb.shape[0] * k)
        finally:
            blocks.close()  # stops the workers at once on an error
    bar.close()
    seconds = time.perf_counter() - started
    views = (stop - start) * k
    what = f"states {start}..{stop - 1} of {n}" if config.shard else f"{n} states"
    echo(f"{config.output}: {plan.env_name}, {what}, {views} views of {config.width}x{config.height} "
         f"in {seconds:.1f} s ({views / seconds:.0f} views/s, GL {backend})")
    for warning in plan.provenance["mujoco_warnings"]:
        echo(f"  warning: MuJoCo: {warning}")
    return {"states": n, "views": views, "seconds": seconds, "views_per_s": views / seconds, "gl": backend,
            "free_cells": plan.provenance["free_cells"]}


def _open_grid(config, plan, camera, noise, card):
    from gridnav.data.dataset import GridWriter

    return GridWriter(config.output, env_name=plan.env_name, source="sim", grid_step_m=plan.grid_step_m,
                      cell=plan.cell, rotation=plan.rotation, pose=plan.pose, next_state=plan.next_state,
                      camera=camera, num_views=config.samples, noise=noise, provenance=plan.provenance,
                      depth=config.depth, card=card)


def _shard_range(n: int, index: int, count: int) -> tuple[int, int]:
    bounds = np.linspace(0, n, count + 1).round().astype(int)
    return int(bounds[index]), int(bounds[index + 1])


class _PartWriter:
    """A shard's part file: the final file's header and the views of states ``start .. stop - 1``."""

    def __init__(self, path, header: dict, arrays: dict, start: int, stop: int, k: int, h: int, w: int,
                 depth: bool):
        import h5py

        from gridnav.outputs import check_free_space, partial_path

        self.path = Path(path)
        self._tmp = partial_path(self.path)
        check_free_space(self.path, (stop - start) * k * h * w * (3 + (4 if depth else 0)), "the part file")
        self._file = h5py.File(self._tmp, "w")
        try:
            self._write_header(header, arrays, start, stop, k, h, w, depth)
        except BaseException:
            self.__exit__(BaseException)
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

    def write_views(self, offset, rgb, pose, valid, depth):
        self._file["rgb"][offset:offset + len(rgb)] = rgb
        self._file["pose"][offset:offset + len(rgb)] = pose
        if depth is not None:
            self._file["depth"][offset:offset + len(rgb)] = depth

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        from gridnav.outputs import deferred_signals, discard, mark_hdf5_unclosed, publish

        if exc_type is not None:
            discard(self._tmp)  # first: frees the space even if closing fails on a full disk
            try:
                self._file.close()
            except Exception:
                mark_hdf5_unclosed()
            return
        try:
            with deferred_signals():
                self._file.close()
                publish(self._tmp, self.path)
        except BaseException:
            discard(self._tmp)
            raise


def _open_part(config, plan, camera, noise, start, stop, card):
    header = {"env_name": plan.env_name, "grid_step_m": plan.grid_step_m, "provenance": plan.provenance,
              "camera": {"width": camera.width, "height": camera.height, "fovy_deg": camera.fovy_deg,
                         "height_m": camera.height_m},
              "noise": asdict(noise), "samples": config.samples, "depth": config.depth,
              "shard_count": config.shard[1], "card": card.attrs()}
    arrays = {"cell": plan.cell, "rotation": plan.rotation, "pose": plan.pose, "next_state": plan.next_state}
    return _PartWriter(config.output, header, arrays, start, stop, config.samples, config.height, config.width,
                       config.depth)


def merge_parts(parts, output, echo=print, card=None) -> dict:
    """Write the grid file of a complete set of part files (see the module docstring); its
    dataset card is the parts' with the fields ``card`` sets replaced."""
    import h5py

    from gridnav.data.dataset import Camera, GridWriter, Noise
    from gridnav.data.hdf5 import READ_ERRORS, open_problems, unreadable
    from gridnav.outputs import provenance_path, refuse_inputs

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
        ranges = sorted((parsed[path][2], parsed[path][3], path) for path, _ in opened)
        covered = 0
        for start, stop, path in ranges:
            if start != covered:
                what = (f"states {covered}..{start - 1} are missing" if start > covered
                        else f"{path} overlaps another part")
                raise GridnavError(f"{output}: the parts do not cover every state once: {what}")
            covered = stop
        if covered != n:
            raise GridnavError(f"{output}: the parts do not cover every state once: states {covered}..{n - 1} "
                               f"are missing (expected {header['shard_count']} parts)")
        try:
            cam = header["camera"]
            camera = Camera.pinhole(cam["width"], cam["height"], cam["fovy_deg"], cam["height_m"])
            provenance = dict(header["provenance"], merged_from=[provenance_path(p) for _, _, p in ranges])
            noise = Noise(**header["noise"])
            samples, depth = header["samples"], header["depth"]
            env_name, step = header["env_name"], header["grid_step_m"]
            stored = header.get("card", {})
            card = Card(**{k: tuple(v) if k == "authors" else v for k, v in stored.items()}).merged(card or Card())
        except (KeyError, TypeError, ValueError) as error:
            raise GridnavError(f"{first_path}: the part file's header is incomplete ({error!r}); "
                               f"render it again") from None
        by_path = {path: f for path, f in opened}
        with GridWriter(output, env_name=env_name, source="sim", grid_step_m=step,
                        cell=arrays["cell"], rotation=arrays["rotation"], pose=arrays["pose"],
                        next_state=arrays["next_state"], camera=camera, num_views=samples,
                        noise=noise, provenance=provenance, depth=depth, card=card) as writer:
            for start, stop, path in ranges:
                f = by_path[path]
                for offset in range(0, stop - start, 64):
                    end = min(offset + 64, stop - start)
                    try:
                        rgb, pose = f["rgb"][offset:end], f["pose"][offset:end]
                        views_depth = f["depth"][offset:end] if "depth" in f else None
                    except READ_ERRORS as error:
                        raise GridnavError(f"{path}: {unreadable(error)}") from None
                    writer.write_views(start + offset, rgb, pose, None, views_depth)
    finally:
        for _, f in opened:
            f.close()
    echo(f"{output}: merged {len(opened)} parts, {n} states")
    return {"states": n, "parts": len(opened)}


def _part_contents(path, f):
    """(header, header arrays, start, stop) of an open part file, each problem naming it."""
    import h5py

    from gridnav.data.hdf5 import READ_ERRORS, storage_problems, unreadable

    try:
        header = json.loads(f.attrs["header"])
        if not isinstance(header, dict):
            raise ValueError("the header is not a JSON object")
        arrays = {name: f[f"header/{name}"][()] for name in f["header"]}
        start, stop = int(f.attrs["start"]), int(f.attrs["stop"])
        for name in ("rgb", "pose"):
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
