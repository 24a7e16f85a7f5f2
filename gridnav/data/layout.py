"""The layout of a grid file (schema v1), described once: where each part of the file lives
(the paths, from :mod:`gridnav.data.schema`, whose dataset table the validator checks) and
how the header (everything but the views) is written, read and carried in part files.

The writer (:class:`gridnav.data.dataset.GridWriter`), the reader
(:class:`gridnav.data.dataset.GridFile`), the part files (:mod:`gridnav.data.parts`) and the
converters (render-scene, import-real, import-zhu, import-kulhanek) all take a
:class:`Header`, so a schema change is made here. ``data/README.md`` documents the tree.
"""

import json
from dataclasses import dataclass, field

import h5py
import numpy as np

from gridnav.data.card import Card, read_card
from gridnav.data.schema import (  # noqa: F401  (the paths: public here too, as layout.RGB ...)
    ACTION_NAMES,
    APPEARANCE,
    BACKGROUND,
    CAMERA,
    CELL,
    CLASS,
    CLASS_NAME,
    DEPTH,
    INSTANCE,
    INSTANCE_CLASS,
    INSTANCE_NAME,
    NEXT_STATE,
    NOISE,
    NUM_ROTATIONS,
    OCCUPANCY,
    POSE,
    RGB,
    ROTATION,
    SCHEMA,
    SCHEMA_VERSION,
    SHORTEST_PATH,
    VALID,
    VIEW_POSE,
)

# ---------------------------------------------------------------- the header's parts

@dataclass
class Camera:
    """The ``camera`` group: the intrinsics of every view in the file.

    intrinsics : (3, 3) float64 pinhole matrix in pixels; NaN entries where the source did
    not record them (likewise ``fovy_deg`` and ``height_m``).
    """

    width: int
    height: int
    fovy_deg: float
    intrinsics: np.ndarray
    height_m: float
    undistorted: bool = True

    @classmethod
    def pinhole(cls, width: int, height: int, fovy_deg: float, height_m: float, undistorted: bool = True):
        """A camera with square pixels and the principal point at the image centre."""
        f = (height / 2) / np.tan(np.radians(fovy_deg) / 2)
        intrinsics = np.array([[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], dtype=np.float64)
        return cls(int(width), int(height), float(fovy_deg), intrinsics, float(height_m), bool(undistorted))

    def attrs(self) -> dict:
        """The ``camera`` group's attributes."""
        return {"width": int(self.width), "height": int(self.height), "fovy_deg": float(self.fovy_deg),
                "intrinsics": np.asarray(self.intrinsics, dtype=np.float64), "height_m": float(self.height_m),
                "undistorted": bool(self.undistorted)}

    @classmethod
    def from_attrs(cls, c):
        return cls(int(c["width"]), int(c["height"]), float(c["fovy_deg"]),
                   np.asarray(c["intrinsics"], dtype=np.float64), float(c["height_m"]), bool(c["undistorted"]))


@dataclass
class Noise:
    """The ``noise`` group: how the views other than view 0 were perturbed.

    ratio : standard deviation (gaussian) or half-width (uniform) of the x, y position
    offsets as a fraction of the grid step; yaw_deg : the same for the yaw, in degrees.
    """

    model: str = "none"
    ratio: float = 0.0
    yaw_deg: float = 0.0
    seed: int = 0

    def attrs(self) -> dict:
        """The ``noise`` group's attributes."""
        return {"model": self.model, "ratio": float(self.ratio), "yaw_deg": float(self.yaw_deg),
                "seed": int(self.seed)}

    @classmethod
    def from_attrs(cls, z):
        return cls(str(z["model"]), float(z["ratio"]), float(z["yaw_deg"]), int(z["seed"]))


@dataclass
class Occupancy:
    """The optional ``map/occupancy`` raster: a top-down free-space image for previews.

    raster : (rows, cols) uint8, 255 free, 0 occupied; row r, column c covers world
    ``x = origin[0] + (c + 0.5)·resolution``, ``y = origin[1] + (r + 0.5)·resolution``.
    """

    raster: np.ndarray
    origin: tuple[float, float]
    resolution: float


@dataclass
class Labels:
    """The ``labels/`` table of a file with segmentation (schema 1.2): what the ids stored in
    ``observations/instance`` and ``observations/class`` mean. Index = id; id 0 of both is
    :data:`~gridnav.data.schema.BACKGROUND` (no geometry: the sky, beyond the far plane).

    instance_name : (I,) str, unique; instance_class : (I,) the class id of each instance
    (0 for the background only); class_name : (C,) str, unique.
    """

    instance_name: list
    instance_class: np.ndarray
    class_name: list

    def __post_init__(self):
        self.instance_name = [str(v) for v in self.instance_name]
        self.class_name = [str(v) for v in self.class_name]
        self.instance_class = np.asarray(self.instance_class, dtype=np.uint16)

    def __eq__(self, other):
        return (isinstance(other, Labels) and self.instance_name == other.instance_name
                and self.class_name == other.class_name
                and np.array_equal(self.instance_class, other.instance_class))

    def problems(self) -> list[str]:
        """What is wrong with the table itself (empty when it is consistent)."""
        problems = []
        for what, names in (("instance", self.instance_name), ("class", self.class_name)):
            if not names or names[0] != BACKGROUND:
                problems.append(f"labels/{what}_name[0] must be {BACKGROUND!r} (id 0 is no geometry)")
            if len(set(names)) != len(names):
                problems.append(f"labels/{what}_name must hold unique names")
            if len(names) > np.iinfo(np.uint16).max + 1:
                problems.append(f"labels/{what}_name holds {len(names)} names; ids are uint16 (at most 65536)")
        if len(self.instance_class) != len(self.instance_name):
            problems.append(f"labels/instance_class has {len(self.instance_class)} entries but labels/instance_name "
                            f"{len(self.instance_name)}: one class per instance")
        elif len(self.instance_class):
            if int(self.instance_class.max()) >= len(self.class_name):
                problems.append(f"labels/instance_class holds {int(self.instance_class.max())}, not a class id "
                                f"(0..{len(self.class_name) - 1})")
            if self.instance_class[0] != 0 or (self.instance_class[1:] == 0).any():
                problems.append("labels/instance_class must be 0 for the background (instance 0) and only for it")
        return problems

    def write(self, f):
        """The three datasets of the ``labels/`` group of an open h5py file."""
        text = h5py.string_dtype("utf-8")
        f.create_dataset(INSTANCE_NAME, data=np.array(self.instance_name, dtype=object), dtype=text)
        f.create_dataset(INSTANCE_CLASS, data=self.instance_class)
        f.create_dataset(CLASS_NAME, data=np.array(self.class_name, dtype=object), dtype=text)

    @classmethod
    def read(cls, f) -> "Labels":
        return cls(list(f[INSTANCE_NAME].asstr()[()]), f[INSTANCE_CLASS][()], list(f[CLASS_NAME].asstr()[()]))

    def json(self) -> dict:
        return {"instance_name": self.instance_name, "instance_class": self.instance_class.tolist(),
                "class_name": self.class_name}

    def class_of(self, instance: str) -> str:
        return self.class_name[int(self.instance_class[self.instance_name.index(instance)])]


@dataclass
class Appearance:
    """The record of a file rendered with randomised appearance (schema 1.2,
    ``render-scene --randomize``): ``observations/appearance`` (N, K, P) float32 holds each
    view's drawn values, named by ``columns`` (P names); its attributes say which ``kinds``
    were randomised, the texture ``pool`` (train or test), the ``seed`` and the pool's texture
    recipes (:func:`gridnav.sim.textures.pool_recipes`)."""

    columns: list
    kinds: list
    pool: str
    seed: int
    recipes: list = field(default_factory=list)

    def attrs(self) -> dict:
        return {"columns": [str(c) for c in self.columns], "kinds": [str(k) for k in self.kinds],
                "pool": self.pool, "seed": int(self.seed), "pool_textures": json.dumps(self.recipes)}

    @classmethod
    def from_attrs(cls, a) -> "Appearance":
        text = [str(v.decode() if isinstance(v, bytes) else v) for v in np.atleast_1d(a["columns"])]
        kinds = [str(v.decode() if isinstance(v, bytes) else v) for v in np.atleast_1d(a["kinds"])]
        return cls(text, kinds, str(a["pool"]), int(a["seed"]), json.loads(a["pool_textures"]))

    def json(self) -> dict:
        return {"columns": list(self.columns), "kinds": list(self.kinds), "pool": self.pool, "seed": int(self.seed),
                "recipes": self.recipes}


# ---------------------------------------------------------------- the header

@dataclass
class Header:
    """Everything a grid file holds but its views and distances: identity, the states and
    their move graph, the camera, the view noise, provenance, the card, and which optional
    parts it has. What every writer gives :class:`~gridnav.data.dataset.GridWriter`.

    cell : (N, 2) int32; rotation : (N,) uint8; pose : (N, 3) nominal x, y, yaw;
    next_state : (N, 4) int32; num_views : K, the views per state; depth : whether the file
    stores ``observations/depth``; occupancy : the optional ``map/occupancy`` raster;
    labels : the label table of a file with segmentation (``observations/instance`` and
    ``observations/class``), None for a file without; appearance : the record of randomised
    appearance (``observations/appearance``), None for a file without.
    """

    env_name: str
    source: str
    grid_step_m: float
    cell: np.ndarray
    rotation: np.ndarray
    pose: np.ndarray
    next_state: np.ndarray
    camera: Camera
    num_views: int
    noise: Noise = field(default_factory=Noise)
    provenance: dict = field(default_factory=dict)
    depth: bool = False
    occupancy: Occupancy | None = None
    card: Card = field(default_factory=Card)
    labels: Labels | None = None
    appearance: Appearance | None = None

    @property
    def num_states(self) -> int:
        return len(self.cell)

    def root_attrs(self, created_with: str, card: Card) -> dict:
        """The file's root attributes, in the order they are written (``card``: the checked card)."""
        return {
            "schema": SCHEMA,
            "schema_version": SCHEMA_VERSION,
            "env_name": str(self.env_name),
            "source": self.source,
            "grid_step_m": float(self.grid_step_m),
            "num_rotations": NUM_ROTATIONS,
            "action_names": list(ACTION_NAMES),
            "created_with": created_with,
            "provenance": json.dumps(self.provenance, sort_keys=True, default=str),
            **card.attrs(),
        }

    @classmethod
    def read(cls, f) -> "Header":
        """The header of an open grid file (h5py), its layout already checked."""
        a = f.attrs
        occupancy = None
        if OCCUPANCY in f:
            occ = f[OCCUPANCY]
            occupancy = Occupancy(occ[()], tuple(float(v) for v in occ.attrs["origin"]),
                                  float(occ.attrs["resolution"]))
        return cls(env_name=str(a["env_name"]), source=str(a["source"]), grid_step_m=float(a["grid_step_m"]),
                   cell=f[CELL][()], rotation=f[ROTATION][()], pose=f[POSE][()], next_state=f[NEXT_STATE][()],
                   camera=Camera.from_attrs(f[CAMERA].attrs), num_views=int(f[RGB].shape[1]),
                   noise=Noise.from_attrs(f[NOISE].attrs), provenance=json.loads(a["provenance"]),
                   depth=DEPTH in f, occupancy=occupancy, card=read_card(a),
                   labels=Labels.read(f) if INSTANCE in f and CLASS in f else None,
                   appearance=Appearance.from_attrs(f[APPEARANCE].attrs) if APPEARANCE in f else None)

    # ------------------------------------------------------------ in part files

    #: the states' arrays a part file stores under ``header/``
    PART_ARRAYS = ("cell", "rotation", "pose", "next_state")

    def part(self, shard_count: int) -> tuple[dict, dict]:
        """(JSON header, arrays) of a render shard's part file: what :meth:`from_part` needs
        to make the final file's header. The pinhole camera is stored by its four numbers."""
        camera = self.camera
        header = {"env_name": self.env_name, "grid_step_m": self.grid_step_m, "provenance": self.provenance,
                  "camera": {"width": camera.width, "height": camera.height, "fovy_deg": camera.fovy_deg,
                             "height_m": camera.height_m},
                  "noise": {"model": self.noise.model, "ratio": self.noise.ratio, "yaw_deg": self.noise.yaw_deg,
                            "seed": self.noise.seed},
                  "samples": self.num_views, "depth": self.depth, "shard_count": shard_count,
                  "card": self.card.attrs(), "labels": self.labels.json() if self.labels else None,
                  "appearance": self.appearance.json() if self.appearance else None}
        return header, {name: getattr(self, name) for name in self.PART_ARRAYS}

    @classmethod
    def from_part(cls, header: dict, arrays: dict) -> "Header":
        """The final file's header from a part file's (see :meth:`part`; rendered scenes only).
        Raises KeyError, TypeError or ValueError where the part's header is incomplete."""
        cam = header["camera"]
        stored = header.get("card", {})  # the card's attributes, as the final file gets them
        return cls(env_name=header["env_name"], source="sim", grid_step_m=header["grid_step_m"],
                   cell=arrays["cell"], rotation=arrays["rotation"], pose=arrays["pose"],
                   next_state=arrays["next_state"],
                   camera=Camera.pinhole(cam["width"], cam["height"], cam["fovy_deg"], cam["height_m"]),
                   num_views=header["samples"], noise=Noise(**header["noise"]), provenance=dict(header["provenance"]),
                   depth=header["depth"], card=read_card(stored),
                   labels=Labels(**header["labels"]) if header.get("labels") else None,
                   appearance=Appearance(**header["appearance"]) if header.get("appearance") else None)
