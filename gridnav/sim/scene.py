"""MuJoCo scenes as grids: where a round robot can stand, and which moves between cells are clear.

Free space comes from the scene's own collision geometry. A probe cylinder of the robot's
radius and height, standing ``CLEARANCE_M`` above the floor, is placed at each cell centre;
the cell is free when MuJoCo's ``mj_geomDistance`` finds every obstacle geom at a positive
distance. A move between two free neighbours is clear when a box probe of the robot's width
spanning the two centres (the area the robot sweeps, besides the two end discs) touches no
obstacle either. Obstacles are all geoms that take part in collisions (``contype`` or
``conaffinity`` non-zero) except the floor; visual-only geoms never block.

A scene may set its defaults in MJCF ``<custom>`` numerics (all optional):
``gridnav_grid_step`` (m), ``gridnav_origin`` (x y of cell (0, 0)'s centre),
``gridnav_camera_height`` (m).
"""

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gridnav.errors import GridnavError, one_line
from gridnav.robot import DEFAULT_GRID_STEP_M, DEFAULT_MAX_STATES, DEFAULT_ROBOT_HEIGHT_M, DEFAULT_ROBOT_RADIUS_M
from gridnav.sim.render import import_mujoco

#: Gap between the floor and the bottom of the probe, so that the floor, rugs and
#: thresholds lower than this never block.
CLEARANCE_M = 0.02
PROBE_BODY = "gridnav_probe"


@dataclass
class SceneGrid:
    """The free cells of a scene at one grid step.

    free : (nx, ny) bool, cell (i, j) centred at ``origin + (i, j) · step``
    blocked : (M, 4) int32 walls ``(i0, j0, i1, j1)`` between free neighbours whose move collides
    """

    free: np.ndarray
    blocked: np.ndarray
    origin: tuple[float, float]
    grid_step_m: float
    floor_geom: str


#: What MuJoCo warned about while gridnav loaded scenes in this process (recorded in a
#: rendered file's provenance and printed with its summary, instead of on stderr).
MUJOCO_WARNINGS: list[str] = []


@contextmanager
def _collect_mujoco_warnings():
    mujoco = import_mujoco()

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda text: MUJOCO_WARNINGS.append(one_line(text)))
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def load_model(path):
    """Compile the MJCF at ``path`` (includes, meshes and textures relative to it)."""
    mujoco = import_mujoco()

    path = Path(path)
    if not path.is_file():
        raise GridnavError(f"{path}: no such scene file")
    try:
        with _collect_mujoco_warnings():
            return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as error:  # MuJoCo reports XML, missing-file and compile errors this way
        raise GridnavError(f"{path}: MuJoCo cannot load the scene: {_first_line(error)}") from None


def load_spec(path):
    mujoco = import_mujoco()

    try:
        with _collect_mujoco_warnings():
            return mujoco.MjSpec.from_file(str(path))
    except ValueError as error:
        raise GridnavError(f"{path}: MuJoCo cannot load the scene: {_first_line(error)}") from None


def compile_spec(spec, path):
    """Compile a spec of the scene at ``path`` (a GridnavError naming it when MuJoCo cannot)."""
    try:
        with _collect_mujoco_warnings():
            return spec.compile()
    except ValueError as error:
        raise GridnavError(f"{path}: MuJoCo cannot compile the scene: {_first_line(error)}") from None


def _first_line(error) -> str:
    text = one_line(error)
    return text[:400]


def scene_numeric(model, name: str):
    """The data of a ``<custom><numeric>`` named ``name``, or None."""
    mujoco = import_mujoco()

    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
    if index < 0:
        return None
    start, size = model.numeric_adr[index], model.numeric_size[index]
    return model.numeric_data[start:start + size].copy()


def find_floor(model, path, floor_geom: str | None = None) -> int:
    """Geom id of the floor: ``floor_geom`` by name, else the one plane (or a geom named 'floor')."""
    mujoco = import_mujoco()

    if floor_geom:
        index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, floor_geom)
        if index < 0:
            raise GridnavError(f"{path}: no geom named {floor_geom!r} (--floor-geom)")
        return index
    planes = np.flatnonzero(model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)
    if len(planes) == 1:
        return int(planes[0])
    named = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    if named >= 0:
        return named
    found = "no plane" if not len(planes) else f"{len(planes)} planes"
    raise GridnavError(f"{path}: cannot tell the floor: the scene has {found} and no geom named 'floor'; "
                       f"name the floor geom with --floor-geom")


def floor_extent(model, data, floor: int, path) -> tuple[np.ndarray, np.ndarray]:
    """(xy_min, xy_max) of the floor: a plane's or box's extent, else the obstacles' bounding box."""
    mujoco = import_mujoco()

    size = model.geom_size[floor]
    centre = data.geom_xpos[floor][:2]
    kind = int(model.geom_type[floor])
    if kind in (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_BOX)) and size[0] > 0 and size[1] > 0:
        axes = np.abs(data.geom_xmat[floor].reshape(3, 3)[:2, :2]) @ size[:2]
        return centre - axes, centre + axes
    obstacles = obstacle_geoms(model, floor)
    if not len(obstacles):
        raise GridnavError(f"{path}: the floor is unbounded and nothing stands on it: no grid to build")
    lo = np.min([data.geom_xpos[g][:2] - model.geom_rbound[g] for g in obstacles], axis=0)
    hi = np.max([data.geom_xpos[g][:2] + model.geom_rbound[g] for g in obstacles], axis=0)
    return lo, hi


def obstacle_geoms(model, floor: int) -> np.ndarray:
    """Geoms that take part in collisions, other than the floor and gridnav's probes."""
    mujoco = import_mujoco()

    probe = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, PROBE_BODY)
    collide = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    ids = np.flatnonzero(collide)
    if probe >= 0:
        ids = ids[model.geom_bodyid[ids] != probe]
    return ids[ids != floor]


class CollisionProbe:
    """Whether a round robot fits at a place in a scene, from the scene's collision geometry
    (see the module docstring): the probe disc at (x, y), and the box of the robot's width and
    ``sweep_length`` it sweeps between two points. Built once per scene: :func:`scene_grid`
    asks it at cell centres; anything that moves the robot continuously can ask anywhere."""

    def __init__(self, path, *, robot_radius: float = DEFAULT_ROBOT_RADIUS_M,
                 robot_height: float = DEFAULT_ROBOT_HEIGHT_M, sweep_length: float = DEFAULT_GRID_STEP_M,
                 floor_geom: str | None = None):
        mujoco = import_mujoco()

        self._mujoco = mujoco
        spec = load_spec(path)
        half_height = (robot_height - CLEARANCE_M) / 2
        body = spec.worldbody.add_body(name=PROBE_BODY, mocap=True, pos=[0, 0, CLEARANCE_M + half_height])
        body.add_geom(name="gridnav_probe_disc", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                      size=[robot_radius, half_height, 0], contype=0, conaffinity=0)
        sweep = spec.worldbody.add_body(name=PROBE_BODY + "_sweep", mocap=True, pos=[0, 0, CLEARANCE_M + half_height])
        sweep.add_geom(name="gridnav_probe_sweep", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=[sweep_length / 2, robot_radius, half_height], contype=0, conaffinity=0)
        self.model = compile_spec(spec, path)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        self.floor = find_floor(self.model, path, floor_geom)
        self.obstacles = obstacle_geoms(self.model, self.floor)
        self._disc = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "gridnav_probe_disc")
        self._sweep = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "gridnav_probe_sweep")

    def disc_clear(self, x: float, y: float) -> bool:
        """The robot standing at (x, y) touches no obstacle."""
        return self._clear(self._disc, x, y, (1, 0, 0, 0))

    def sweep_clear(self, x: float, y: float, yaw: float) -> bool:
        """The box the robot sweeps, centred at (x, y) and long along ``yaw``, touches no obstacle."""
        return self._clear(self._sweep, x, y, (np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)))

    def _clear(self, probe: int, x: float, y: float, quat) -> bool:
        mujoco, model, data = self._mujoco, self.model, self.data
        mocap = model.body_mocapid[model.geom_bodyid[probe]]
        data.mocap_pos[mocap][:2] = (x, y)
        data.mocap_quat[mocap] = quat
        mujoco.mj_kinematics(model, data)
        centre, reach = data.geom_xpos[probe], model.geom_rbound[probe]
        for g in self.obstacles:  # bounding spheres apart: no contact (planes have rbound 0: always test)
            if model.geom_rbound[g] > 0 and np.linalg.norm(data.geom_xpos[g] - centre) > model.geom_rbound[g] + reach:
                continue
            if mujoco.mj_geomDistance(model, data, probe, int(g), 1e-3, None) < 0:
                return False
        return True


def scene_grid(path, *, grid_step: float | None = None, robot_radius: float = DEFAULT_ROBOT_RADIUS_M,
               robot_height: float = DEFAULT_ROBOT_HEIGHT_M, floor_geom: str | None = None,
               max_states: int = DEFAULT_MAX_STATES) -> SceneGrid:
    """Free cells and blocked moves of the scene at ``path`` (see the module docstring); refuses
    a floor whose grid could hold more than ``max_states`` states."""
    mujoco = import_mujoco()

    path = Path(path)
    if not robot_radius > 0 or not robot_height > CLEARANCE_M:
        raise GridnavError(f"robot radius must be > 0 and height > {CLEARANCE_M} m, got {robot_radius}, {robot_height}")
    base = load_model(path)
    step = float(grid_step or first_number(scene_numeric(base, "gridnav_grid_step")) or DEFAULT_GRID_STEP_M)
    if not (np.isfinite(step) and step > 0):
        raise GridnavError(f"{path}: the grid step must be a finite number of metres > 0, got {step} "
                           f"(gridnav_grid_step in the scene, or --grid-step)")
    probe = CollisionProbe(path, robot_radius=robot_radius, robot_height=robot_height, sweep_length=step,
                           floor_geom=floor_geom)
    model, data, floor = probe.model, probe.data, probe.floor
    floor_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, floor) or f"geom {floor}"
    lo, hi = floor_extent(model, data, floor, path)
    origin = scene_numeric(base, "gridnav_origin")
    if origin is not None and (len(origin) < 2 or not np.isfinite(origin[:2]).all()):
        raise GridnavError(f"{path}: gridnav_origin must be two finite numbers (x y of cell (0, 0) in metres), "
                           f"got {' '.join(f'{v:g}' for v in origin)}")
    origin = np.asarray(origin[:2], dtype=np.float64) if origin is not None else lo + step / 2
    if not np.isfinite([*lo, *hi]).all():
        raise GridnavError(f"{path}: the floor's extent is not finite; give the floor a finite size")
    cells = np.floor((hi - origin) / step + 0.5 + 1e-9)
    if 4 * float(np.prod(np.maximum(cells, 0))) > max_states:
        states = 4 * float(np.prod(cells))
        raise GridnavError(f"{path}: the floor ({hi[0] - lo[0]:.1f} x {hi[1] - lo[1]:.1f} m) at a grid step of "
                           f"{step:g} m holds up to {cells[0]:.0f} x {cells[1]:.0f} cells, {states:.0f} states, whose "
                           f"distance matrix would take {2 * states * states / 1e9:.1f} GB; pass a larger --grid-step, "
                           f"or raise the limit of {max_states} with --max-states")
    counts = cells.astype(int)
    if (counts < 1).any():
        raise GridnavError(f"{path}: the floor ({hi[0] - lo[0]:.2f} x {hi[1] - lo[1]:.2f} m) is smaller "
                           f"than one grid step of {step} m")
    free = np.zeros(counts, dtype=bool)
    for i, j in np.ndindex(*counts):
        x, y = origin + np.array([i, j]) * step
        free[i, j] = probe.disc_clear(x, y)
    if not free.any():
        raise GridnavError(f"{path}: no free cell: a robot of radius {robot_radius} m fits nowhere on the "
                           f"{counts[0]} x {counts[1]} grid of step {step} m (try a smaller --robot-radius)")
    blocked = []
    for i, j in np.argwhere(free):
        x, y = origin + np.array([i, j]) * step
        if i + 1 < counts[0] and free[i + 1, j] and not probe.sweep_clear(x + step / 2, y, 0.0):
            blocked.append((i, j, i + 1, j))
        if j + 1 < counts[1] and free[i, j + 1] and not probe.sweep_clear(x, y + step / 2, np.pi / 2):
            blocked.append((i, j, i, j + 1))
    return SceneGrid(free=free, blocked=np.array(blocked, dtype=np.int32).reshape(-1, 4),
                     origin=(float(origin[0]), float(origin[1])), grid_step_m=step, floor_geom=floor_name)


def first_number(values):
    """The first of a scene's numeric values as a float (None when there is none)."""
    return None if values is None or not len(values) else float(values[0])
