"""The typed options of ``gridnav import-real`` (:class:`ImportConfig`): one source of their
defaults, which the command line shows in its help."""

from dataclasses import dataclass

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
