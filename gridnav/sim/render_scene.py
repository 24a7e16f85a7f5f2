"""``gridnav render-scene``: a MuJoCo scene into a grid environment file (or shards' part files).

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
``gridnav merge`` (:mod:`gridnav.data.parts`) checks that the parts come from the same scene
and options, that they cover every state exactly once, and writes the grid file.
"""

import sys
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from gridnav.data.card import Card
from gridnav.data.dataset import GridWriter
from gridnav.data.layout import Appearance, Camera, Header, Labels, Noise
from gridnav.data.parts import PART_SCHEMA, PartWriter, merge_parts  # noqa: F401  (public here too)
from gridnav.errors import GridnavError
from gridnav.robot import (
    DEFAULT_CAMERA_HEIGHT_M,
)
from gridnav.sim.config import RenderConfig
from gridnav.sim.render import SHADOW_SIZE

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
    labels: Labels | None = None   # with --segmentation: the label table
    geom_instance: np.ndarray | None = None  # and each geom's instance id (sim.labels.scene_labels)
    appearance: Appearance | None = None  # with --randomize: what each view records

    @property
    def num_states(self) -> int:
        return len(self.cell)


def plan_scene(config: RenderConfig, backend: str) -> Plan:
    """Free space, grid, poses and view poses of the scene (no rendering)."""
    import mujoco

    from gridnav import __version__
    from gridnav.data.grid import build_grid, nominal_poses
    from gridnav.outputs import file_sha256, provenance_path
    from gridnav.sim.appearance import Randomizer, pool_model
    from gridnav.sim.labels import scene_labels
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
    labels, geom_instance = scene_labels(model) if config.segmentation else (None, None)
    appearance = None
    randomization = _randomization(config)
    if randomization is not None:
        columns = Randomizer(pool_model(scene, randomization), randomization).columns()
        if not columns:
            raise GridnavError(f"{scene}: nothing to randomise: the scene has no "
                               f"{' and no '.join(randomization.kinds)} (--randomize)")
        appearance = Appearance(columns, list(randomization.kinds), randomization.pool, randomization.seed,
                                randomization.recipes())
    return Plan(env_name=config.env_name or scene.stem, grid_step_m=step, cell=graph.cell,
                rotation=graph.rotation, pose=pose, next_state=graph.next_state, view_pose=view_pose,
                camera_height_m=float(height), provenance=provenance, labels=labels, geom_instance=geom_instance,
                appearance=appearance)


def _randomization(config: RenderConfig):
    from gridnav.sim.appearance import Randomization, parse_kinds

    kinds = parse_kinds(config.randomize)
    return Randomization(kinds, config.randomize_pool, config.seed) if kinds else None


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
    """Renders all K views (and depth, label maps, the drawn appearance) of given states; one
    per process. ``labels``: None, or (the label table, each geom's instance id) for
    segmentation; ``randomization``: None, or the appearance randomisation (sim.appearance)."""

    def __init__(self, scene, width, height, fovy, shadows, depth, camera_height, labels=None,
                 randomization=None):
        from gridnav.sim.appearance import Randomizer, pool_model
        from gridnav.sim.render import ViewRenderer
        from gridnav.sim.scene import load_model

        model = pool_model(scene, randomization) if randomization is not None else load_model(scene)
        self.renderer = ViewRenderer(model, width, height, fovy, shadows=shadows)
        self.randomizer = Randomizer(model, randomization) if randomization is not None else None
        self.appearance_width = len(self.randomizer.columns()) if self.randomizer is not None else 0
        self.size = (height, width)
        self.depth = depth
        self.camera_height = camera_height
        self.labels = labels

    def __call__(self, view_pose: np.ndarray, first: int = 0):
        """view_pose : (B, K, 3) of states ``first ..`` -> rgb (B, K, H, W, 3) uint8, depth
        (B, K, H, W) float32 or None, (instance, class) (B, K, H, W) uint16 each or None, the
        drawn appearance (B, K, P) float32 or None."""
        h = self.camera_height
        rgb = np.empty(view_pose.shape[:2] + self.size + (3,), dtype=np.uint8)
        appearance = None
        if self.randomizer is not None:
            appearance = np.empty(view_pose.shape[:2] + (self.appearance_width,), dtype=np.float32)
        for b, k in np.ndindex(*view_pose.shape[:2]):
            if appearance is not None:
                appearance[b, k] = self.randomizer.apply(first + b, k)
                self.renderer.refresh()
            self.renderer.render(*view_pose[b, k], h, out=rgb[b, k])
        depth = None
        if self.depth:
            depth = np.empty(view_pose.shape[:2] + self.size, dtype=np.float32)
            for b, k in np.ndindex(*view_pose.shape[:2]):
                self.renderer.render_depth(*view_pose[b, k], h, out=depth[b, k])
        segmentation = None
        if self.labels is not None:
            from gridnav.sim.labels import label_maps

            table, lookup = self.labels
            instance = np.empty(view_pose.shape[:2] + self.size, dtype=np.uint16)
            classes = np.empty_like(instance)
            for b, k in np.ndindex(*view_pose.shape[:2]):
                ids = self.renderer.render_segmentation(*view_pose[b, k], h)
                instance[b, k], classes[b, k] = label_maps(ids, lookup, table)
            segmentation = (instance, classes)
        return rgb, depth, segmentation, appearance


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
    return start, _worker(view_pose, start)


def _rendered_blocks(config: RenderConfig, plan: Plan, backend: str, start: int, stop: int):
    """Yield ``(first_state, rgb, depth, segmentation, appearance)`` for states ``start .. stop - 1``, in order."""
    args = (config.scene, config.width, config.height, config.fovy, config.shadows, config.depth,
            plan.camera_height_m, (plan.labels, plan.geom_instance) if plan.labels is not None else None,
            _randomization(config))
    if config.workers == 1:
        render = _StateRenderer(*args)
        try:
            for first in range(start, stop, TASK_STATES):
                yield first, *render(plan.view_pose[first:min(first + TASK_STATES, stop)], first)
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
                first_done, views = pending.popleft().result()
                yield first_done, *views
        while pending:
            first_done, views = pending.popleft().result()
            yield first_done, *views
    except BaseException:  # an error or a signal: drop the queued work, let the running tasks end (a second)
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def render_scene(config: RenderConfig, *, progress: bool | None = None, echo=print, card=None) -> dict:
    """Render the scene into a grid file (or a part file with ``config.shard``), with the
    dataset card ``card`` (a :class:`gridnav.data.annotate.Card`); returns a summary."""
    from tqdm import tqdm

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
            for first, rgb, depth, segmentation, appearance in blocks:
                offset = first - start if config.shard is not None else first  # a part file starts at 0
                writer.write_views(offset, rgb, plan.view_pose[first:first + len(rgb)], None, depth,
                                   *(segmentation or (None, None)), appearance)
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


def _header(config, plan, camera, noise, card) -> Header:
    """The grid file's header: the planned scene, rendered with ``config``."""
    return Header(env_name=plan.env_name, source="sim", grid_step_m=plan.grid_step_m, cell=plan.cell,
                  rotation=plan.rotation, pose=plan.pose, next_state=plan.next_state, camera=camera,
                  num_views=config.samples, noise=noise, provenance=plan.provenance, depth=config.depth, card=card,
                  labels=plan.labels, appearance=plan.appearance)


def _open_grid(config, plan, camera, noise, card):
    return GridWriter(config.output, _header(config, plan, camera, noise, card))


def _shard_range(n: int, index: int, count: int) -> tuple[int, int]:
    bounds = np.linspace(0, n, count + 1).round().astype(int)
    return int(bounds[index]), int(bounds[index + 1])


def _open_part(config, plan, camera, noise, start, stop, card):
    return PartWriter(config.output, _header(config, plan, camera, noise, card), start, stop, config.shard[1])


