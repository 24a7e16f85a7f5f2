"""The typed configurations of the data commands, ``render-scene`` (:class:`RenderConfig`)
and ``import-real`` (:class:`ImportConfig`): one source of their defaults, which the command
line shows in its help. Imports nothing heavy, so ``gridnav --help`` stays instant."""

import math
from dataclasses import dataclass, fields

from .errors import GridnavError
from .render import GL_CHOICES
from .robot import (
    DEFAULT_FOVY_DEG,
    DEFAULT_MAX_STATES,
    DEFAULT_ROBOT_HEIGHT_M,
    DEFAULT_ROBOT_RADIUS_M,
)


def default(config_class, name: str):
    """The default of the field ``name`` of a configuration dataclass."""
    return next(f.default for f in fields(config_class) if f.name == name)


@dataclass
class RenderConfig:
    """Options of ``gridnav render-scene`` (one source of defaults; saved in provenance)."""

    scene: str
    output: str
    grid_step: float | None = None      # metres; default: the scene's gridnav_grid_step, else 0.5
    width: int = 128
    height: int = 128
    samples: int = 5                    # K views per state
    noise: str = "gaussian"
    noise_ratio: float = 0.1            # ρ
    yaw_noise: float = 0.0              # degrees
    camera_height: float | None = None  # metres; default: the scene's gridnav_camera_height, else 0.3
    fovy: float = DEFAULT_FOVY_DEG
    robot_radius: float = DEFAULT_ROBOT_RADIUS_M
    robot_height: float = DEFAULT_ROBOT_HEIGHT_M
    seed: int = 0
    gl: str = "auto"
    shadows: bool = False
    depth: bool = False
    workers: int = 1
    shard: tuple[int, int] | None = None  # (index, count), index from 0
    floor_geom: str | None = None
    env_name: str | None = None         # default: the scene file's stem
    max_states: int = DEFAULT_MAX_STATES  # refuse larger grids before planning

    def check(self):
        if self.noise not in ("none", "gaussian", "uniform"):
            raise GridnavError(f"--noise must be none, gaussian or uniform, got {self.noise!r}")
        if self.gl not in GL_CHOICES:
            raise GridnavError(f"unknown GL backend {self.gl!r}: choose one of {', '.join(GL_CHOICES)}")
        if self.samples < 1 or self.width < 1 or self.height < 1 or self.workers < 1:
            raise GridnavError("--samples, --size and --workers must be positive")
        if not (0 <= self.noise_ratio < math.inf and 0 <= self.yaw_noise < math.inf):
            raise GridnavError(f"--noise-ratio and --yaw-noise must be finite numbers >= 0, got {self.noise_ratio}, "
                               f"{self.yaw_noise}")
        for name in ("grid_step", "camera_height", "fovy", "robot_radius", "robot_height"):
            value = getattr(self, name)
            if value is not None and not (0 < value < math.inf):
                raise GridnavError(f"--{name.replace('_', '-')} must be a finite number > 0, got {value}")
        if self.shard is not None and not 0 <= self.shard[0] < self.shard[1]:
            raise GridnavError(f"--shard must be I/N with 1 <= I <= N, got {self.shard[0] + 1}/{self.shard[1]}")


#: The occupancy resolutions (metres per pixel) an import takes: finer than 0.1 mm or coarser than
#: 10 m per pixel is a typo (a map_server map is about 0.05 m per pixel).
OCCUPANCY_RESOLUTION_M = (1e-4, 10.0)


@dataclass
class ImportConfig:
    """Options of ``gridnav import-real`` (one source of defaults; saved in provenance)."""

    folder: str
    output: str
    pattern: str | None = None
    poses: str | None = None
    units: str = "cells"                # pattern x, y: "cells" or "m"
    yaw_units: str = "deg"              # pattern yaw: "deg" or "index"
    grid_step: float | None = None      # α in metres; required for poses in metres
    origin: tuple[float, float] = (0.0, 0.0)
    pos_tolerance: float | None = None  # metres; default α/4
    yaw_tolerance: float = 20.0         # degrees
    calibration: str | None = None
    width: int = 128
    height: int = 128
    blocked: str | None = None
    occupancy: str | None = None        # ROS map_server YAML, or an image with the two options below
    occupancy_resolution: float | None = None
    occupancy_origin: tuple[float, float] | None = None
    require_all_rotations: bool = False
    strict: bool = False
    env_name: str | None = None
    workers: int = 2
    max_photo_megapixels: float = 64.0  # photos declaring more are rejected before decoding
    max_cells: int = 1_000_000          # cells the photographed area may span (a typo in a pose asks for more)
