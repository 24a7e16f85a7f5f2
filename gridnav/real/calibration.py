"""Camera calibrations in ROS ``camera_info`` YAML, and the image transform built from one.

A calibration file holds ``image_width``, ``image_height``, ``camera_matrix``,
``distortion_model``, ``distortion_coefficients``, ``rectification_matrix`` and
``projection_matrix`` (each matrix a ``{rows, cols, data}`` mapping). Common variants are
accepted with a warning: a missing ``distortion_model`` (plumb_bob), missing distortion
coefficients (none), matrices given as flat lists, and the message-style keys ``K``, ``D``,
``R``, ``P`` (or ``k``, ``d``, ``r``, ``p``).

:class:`ImageTransform` maps a photo to the stored image: undistort with maps computed once
(``cv2.initUndistortRectifyMap`` + ``cv2.remap``), then centre-crop to the target aspect
ratio and resize; it tracks the intrinsics of the result.
"""

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from gridnav.errors import GridnavError, one_line, read_text

MODELS = ("plumb_bob", "rational_polynomial", "equidistant")
_ALIASES = {"camera_matrix": ("K", "k"), "distortion_coefficients": ("D", "d"),
            "rectification_matrix": ("R", "r"), "projection_matrix": ("P", "p")}


@dataclass
class Calibration:
    """A pinhole camera with lens distortion, as in ROS ``sensor_msgs/CameraInfo``."""

    width: int
    height: int
    camera_matrix: np.ndarray          # (3, 3)
    distortion_model: str
    distortion: np.ndarray             # (n,)
    rectification: np.ndarray          # (3, 3)
    projection: np.ndarray             # (3, 4)
    warnings: list = field(default_factory=list)


def load_calibration(path) -> Calibration:
    """Read a ROS camera_info YAML file (see the module docstring)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(read_text(path, "calibration"))
    except yaml.YAMLError as error:
        raise GridnavError(f"{path}: not valid YAML ({one_line(error)[:200]})") from None
    if not isinstance(data, dict):
        raise GridnavError(f"{path}: expected a ROS camera_info YAML mapping (image_width, camera_matrix, ...)")
    warnings = []

    def matrix(name, shape, required=True, default=None):
        value = data.get(name)
        if value is None:
            for alias in _ALIASES.get(name, ()):
                if alias in data:
                    value = data[alias]
                    warnings.append(f"{name} read from the message-style key {alias!r}")
                    break
        if value is None:
            if required:
                raise GridnavError(f"{path}: {name} is missing (a ROS camera_info YAML needs image_width, "
                                   f"image_height, camera_matrix, distortion_coefficients, ...)")
            return default
        if isinstance(value, dict):
            value = value.get("data")
        elif isinstance(value, list):
            warnings.append(f"{name} given as a flat list, not {{rows, cols, data}}")
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise GridnavError(f"{path}: {name} must hold numbers, got {value!r}") from None
        if shape is not None and array.size != int(np.prod(shape)):
            raise GridnavError(f"{path}: {name} has {array.size} numbers, expected {int(np.prod(shape))}")
        if not np.isfinite(array).all():
            raise GridnavError(f"{path}: {name} holds a value that is not finite (NaN or infinite): {value!r}")
        return array.reshape(shape) if shape is not None else array.reshape(-1)

    sizes = [data.get("image_width"), data.get("image_height")]
    if not all((isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer())
               for v in sizes):
        raise GridnavError(f"{path}: image_width and image_height must be whole numbers of pixels, got "
                           f"{' and '.join(repr(v) for v in sizes)}; write the size the camera was calibrated at, "
                           f"e.g. image_width: 640")
    width, height = (int(v) for v in sizes)
    if not (1 <= width <= 100_000 and 1 <= height <= 100_000):
        raise GridnavError(f"{path}: image_width and image_height must be 1..100000 pixels, got {width}x{height}")
    camera_matrix = matrix("camera_matrix", (3, 3))
    if not (camera_matrix[0, 0] > 0 and camera_matrix[1, 1] > 0):
        raise GridnavError(f"{path}: camera_matrix must have positive focal lengths fx, fy, got "
                           f"{camera_matrix[0, 0]:g}, {camera_matrix[1, 1]:g}")
    model = data.get("distortion_model")
    if not model:
        model = "plumb_bob"
        warnings.append("no distortion_model: assuming plumb_bob")
    if model not in MODELS:
        raise GridnavError(f"{path}: distortion_model {model!r} is not supported (use one of {', '.join(MODELS)})")
    distortion = matrix("distortion_coefficients", None, required=False)
    if distortion is None:
        distortion = np.zeros(4 if model == "equidistant" else 5)
        warnings.append("no distortion_coefficients: assuming no distortion")
    counts = (4,) if model == "equidistant" else (4, 5, 8, 12, 14)
    if distortion.size not in counts:
        raise GridnavError(f"{path}: {model} takes {' or '.join(map(str, counts))} distortion coefficients, got "
                           f"{distortion.size}")
    rectification = matrix("rectification_matrix", (3, 3), required=False, default=np.eye(3))
    projection = matrix("projection_matrix", (3, 4), required=False)
    if projection is None:
        projection = np.column_stack([camera_matrix, np.zeros(3)])
        warnings.append("no projection_matrix: using the camera matrix")
    return Calibration(width, height, camera_matrix, model, distortion, rectification, projection, warnings)


@dataclass
class ImageTransform:
    """Photo (source size) -> stored image (target size), with the stored image's intrinsics."""

    source_size: tuple[int, int]        # (width, height) of the photos
    target_size: tuple[int, int]        # (width, height) stored
    calibration: Calibration | None = None

    def __post_init__(self):
        w, h = self.source_size
        self._maps = None
        intrinsics = np.full((3, 3), np.nan)
        if self.calibration is not None:
            c = self.calibration
            new = c.projection[:, :3]
            if c.distortion_model == "equidistant":
                self._maps = cv2.fisheye.initUndistortRectifyMap(c.camera_matrix, c.distortion[:4], c.rectification,
                                                                 new, (w, h), cv2.CV_16SC2)
            else:
                self._maps = cv2.initUndistortRectifyMap(c.camera_matrix, c.distortion, c.rectification, new,
                                                         (w, h), cv2.CV_16SC2)
            intrinsics = new.copy()
        # centre crop to the target aspect ratio, then resize
        tw, th = self.target_size
        if w * th > h * tw:   # too wide: crop the sides
            cw, ch = round(h * tw / th), h
        else:
            cw, ch = w, round(w * th / tw)
        self._crop = ((w - cw) // 2, (h - ch) // 2, cw, ch)
        x0, y0 = self._crop[:2]
        scale = np.diag([tw / cw, th / ch, 1.0])
        shift = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]])
        # pixel-centre convention: x' = (x + 0.5) * s - 0.5 after the crop
        centre = np.array([[1, 0, 0.5 * (tw / cw - 1)], [0, 1, 0.5 * (th / ch - 1)], [0, 0, 1.0]])
        self.intrinsics = centre @ scale @ shift @ intrinsics if self.calibration is not None else intrinsics

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if self._maps is not None:
            image = cv2.remap(image, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        x0, y0, cw, ch = self._crop
        image = image[y0:y0 + ch, x0:x0 + cw]
        if (cw, ch) != self.target_size:
            image = cv2.resize(image, self.target_size, interpolation=cv2.INTER_AREA)
        return image
