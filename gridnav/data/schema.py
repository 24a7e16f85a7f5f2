"""Constants of the HDF5 grid schema v1 (the contract documented in ``data/README.md``)."""

import numpy as np

SCHEMA = "gridnav.grid"
SCHEMA_VERSION = "1.2"  # 1.1: the optional dataset card; 1.2: optional segmentation; 1.0 and 1.1 files stay valid
SCHEMA_MAJOR = 1

#: The action order everywhere in gridnav: columns of ``graph/next_state``.
ACTION_NAMES = ("forward", "backward", "turn_left", "turn_right")
FORWARD, BACKWARD, TURN_LEFT, TURN_RIGHT = range(4)
NUM_ROTATIONS = 4

#: Unit step of the cell index for each rotation: 0 faces +x, each step a quarter turn
#: counter-clockwise (seen from above, z up), so 1 faces +y.
HEADINGS = np.array([[1, 0], [0, 1], [-1, 0], [0, -1]], dtype=np.int64)

SOURCES = ("sim", "real")
NOISE_MODELS = ("none", "gaussian", "uniform")

#: Sentinel of ``graph/next_state`` (a blocked move) and ``graph/shortest_path`` (unreachable).
NONE = -1


def parse_version(text: str) -> tuple[int, int]:
    """``"1.0"`` -> ``(1, 0)``; raises ValueError on anything else."""
    major, minor = str(text).split(".")
    return int(major), int(minor)


def distance_dtype(max_distance: int) -> np.dtype:
    """int16 when every distance fits (the usual case), else int32."""
    return np.dtype(np.int16) if max_distance <= np.iinfo(np.int16).max else np.dtype(np.int32)


#: Where each part of a file lives (the tree of ``data/README.md``).
CELL = "states/cell"
ROTATION = "states/rotation"
POSE = "states/pose"
RGB = "observations/rgb"
VIEW_POSE = "observations/pose"
VALID = "observations/valid"
DEPTH = "observations/depth"
INSTANCE = "observations/instance"
CLASS = "observations/class"
APPEARANCE = "observations/appearance"
#: The attributes of ``observations/appearance`` (schema 1.2, render-scene --randomize).
APPEARANCE_ATTRS = ("columns", "kinds", "pool", "seed", "pool_textures")
APPEARANCE_POOLS = ("train", "test")
APPEARANCE_KINDS = ("lights", "materials", "textures")
INSTANCE_NAME = "labels/instance_name"
INSTANCE_CLASS = "labels/instance_class"
CLASS_NAME = "labels/class_name"
#: The schema version that introduced segmentation (``observations/instance``,
#: ``observations/class`` and the ``labels/`` table) and ``observations/appearance``.
SEGMENTATION_VERSION = (1, 2)
#: Id 0 of both label maps: no geometry (the sky, beyond the far plane).
BACKGROUND = "background"
NEXT_STATE = "graph/next_state"
SHORTEST_PATH = "graph/shortest_path"
OCCUPANCY = "map/occupancy"
CAMERA = "camera"
NOISE = "noise"

#: Every dataset of the layout: path, allowed dtypes, shape in the symbols N (states),
#: K (views per state), H, W (image size), P (recorded appearance values), and whether a
#: file must have it.
DATASETS = (
    (CELL, ("int32",), ("N", 2), True),
    (ROTATION, ("uint8",), ("N",), True),
    (POSE, ("float32",), ("N", 3), True),
    (RGB, ("uint8",), ("N", "K", "H", "W", 3), True),
    (VIEW_POSE, ("float32",), ("N", "K", 3), True),
    (VALID, ("bool",), ("N", "K"), True),
    (DEPTH, ("float32",), ("N", "K", "H", "W"), False),
    (INSTANCE, ("uint16",), ("N", "K", "H", "W"), False),
    (CLASS, ("uint16",), ("N", "K", "H", "W"), False),
    (APPEARANCE, ("float32",), ("N", "K", "P"), False),
    (NEXT_STATE, ("int32",), ("N", 4), True),
    (SHORTEST_PATH, ("int16", "int32"), ("N", "N"), True),
)

#: Root attributes a file must have, with the Python types their values read as.
ROOT_ATTRS = ("schema", "schema_version", "env_name", "source", "grid_step_m", "num_rotations",
              "action_names", "created_with", "provenance")
CAMERA_ATTRS = ("width", "height", "fovy_deg", "intrinsics", "height_m", "undistorted")
NOISE_ATTRS = ("model", "ratio", "yaw_deg", "seed")
