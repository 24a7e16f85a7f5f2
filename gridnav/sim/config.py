"""The typed options of ``gridnav render-scene`` (:class:`RenderConfig`): one source of their
defaults, which the command line shows in its help. Imports nothing heavy (not MuJoCo), so
``gridnav --help`` stays instant."""

import math
from dataclasses import dataclass, fields

from gridnav.errors import GridnavError
from gridnav.robot import (
    DEFAULT_FOVY_DEG,
    DEFAULT_MAX_STATES,
    DEFAULT_ROBOT_HEIGHT_M,
    DEFAULT_ROBOT_RADIUS_M,
)
from gridnav.sim.render import GL_CHOICES


def default(config_class, name: str):
    """The default of the field ``name`` of a configuration dataclass (``RenderConfig``,
    ``ImportConfig``): what the command line's help shows."""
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
    segmentation: bool = False          # per-view instance and class ids (schema 1.2)
    randomize: str | None = None        # appearance randomisation: lights,materials,textures (sim.appearance)
    randomize_pool: str = "train"       # the texture pool: train or test (disjoint)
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
        from gridnav.sim.appearance import Randomization, parse_kinds  # here: the CLI's --help imports this

        Randomization(parse_kinds(self.randomize), self.randomize_pool)  # refuses an unknown kind or pool
        if self.shard is not None and not 0 <= self.shard[0] < self.shard[1]:
            raise GridnavError(f"--shard must be I/N with 1 <= I <= N, got {self.shard[0] + 1}/{self.shard[1]}")
