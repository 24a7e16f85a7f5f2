"""``gridnav import-real``: folders of robot photos taken at grid positions into a grid file.

Three input layouts (see ``data/README.md`` for details):

- **pattern**: ``--pattern "{x}_{y}_{yaw}.jpg"`` matched against every image file's name (or
  path relative to the folder, when the pattern has a ``/``); ``x``, ``y`` are grid indices
  (``--units cells``) or metres (``--units m``), ``yaw`` degrees (``--yaw-units deg``) or a
  rotation index (``--yaw-units index``), and ``{k}`` an optional shot index.
- **manifest**: ``--poses poses.csv`` with columns ``image, x, y, yaw`` (metres, degrees):
  continuous odometry or map poses, snapped to the grid.
- **info**: an ``images/`` folder beside an ``info.txt`` of lines
  ``index grid_x grid_y grid_rot odom_x odom_y odom_yaw map_x map_y map_yaw``, as written by
  TurtleBot grid collectors; the grid indices are used as given and the map pose is each
  shot's actual pose.

Poses in metres are snapped to the nearest cell ``origin + (i, j)·α`` and rotation (0 faces
+x, counter-clockwise); a shot further than ``--pos-tolerance`` or ``--yaw-tolerance`` from
it is rejected. The shots of one state become its K views, best first: by position error
plus α/90° times the yaw error. Every state needs all four rotations of its cell (turns
always succeed): a cell that lacks some is left out and reported (fatal with
``--require-all-rotations``). Forward and backward moves join neighbouring photographed
cells unless ``--blocked`` lists the wall or ``--occupancy`` shows one on the way.
"""

import csv
import hashlib
import json
import math
import re
import struct
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gridnav.data.dataset import GridWriter
from gridnav.data.grid import build_grid
from gridnav.data.layout import Camera, Header, Noise, Occupancy
from gridnav.errors import GridnavError, one_line, os_problem, read_text
from gridnav.outputs import (
    atomic_output,
    check_output,
    discard,
    file_sha256,
    partial_path,
    provenance_path,
    publish,
    refuse_inputs,
)
from gridnav.real.calibration import ImageTransform, load_calibration
from gridnav.real.config import OCCUPANCY_RESOLUTION_M, ImportConfig

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}
NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
INFO_COLUMNS = ("index", "grid_x", "grid_y", "grid_rot", "odom_x", "odom_y", "odom_yaw", "map_x", "map_y", "map_yaw")

#: The import options that name files or folders: provenance records them by name
#: (:func:`gridnav.outputs.provenance_path`).
PATH_OPTIONS = ("folder", "output", "poses", "calibration", "blocked", "occupancy")


@dataclass
class Shot:
    """One photo and the state it shows."""

    path: Path
    name: str                 # path relative to the input folder
    cell: tuple[int, int]
    rotation: int
    pose: tuple[float, float, float]   # actual x, y (m), yaw (rad)
    error_m: float = 0.0
    error_deg: float = 0.0
    order: int = 0            # {k} or input order, to break ties


@dataclass
class Report:
    """The coverage report: what was imported, what was left out and why."""

    rejected: list = field(default_factory=list)   # {"file", "reason"}
    notes: list = field(default_factory=list)      # {"file", "note"}
    warnings: list = field(default_factory=list)

    def reject(self, name, reason):
        self.rejected.append({"file": str(name), "reason": reason})

    def note(self, name, text):
        self.notes.append({"file": str(name), "note": text})


# ---------------------------------------------------------------- side files

#: Longest field of a pose manifest (csv's own limit is 128 KiB; no pose needs more).
CSV_FIELD_LIMIT = 1 << 16


class text_file:
    """A side file open as UTF-8 text whose decoding and csv errors name the file."""

    def __init__(self, path, what: str):
        self.path, self.what = Path(path), what

    def __enter__(self):
        try:
            self._stream = open(self.path, newline="", encoding="utf-8")
        except OSError as error:
            raise GridnavError(f"{self.path}: cannot read the {self.what} ({os_problem(error)})") from None
        self._limit = csv.field_size_limit(CSV_FIELD_LIMIT)  # csv's limit is process-wide: restored on exit
        return self._stream

    def __exit__(self, kind, error, tb):
        self._stream.close()
        csv.field_size_limit(self._limit)
        if isinstance(error, UnicodeDecodeError):
            raise GridnavError(f"{self.path}: the {self.what} is not UTF-8 text (byte {error.start}); "
                               f"save it as UTF-8") from None
        if isinstance(error, csv.Error):
            raise GridnavError(f"{self.path}: the {self.what} is not valid CSV ({error}); check the quoting "
                               f"(fields are at most {CSV_FIELD_LIMIT} characters)") from None
        return False


# ---------------------------------------------------------------- layouts

def collect_shots(config: ImportConfig, report: Report) -> tuple[list[Shot], str]:
    """The shots of the folder in its layout, and the layout's name."""
    folder = Path(config.folder)
    if not folder.is_dir():
        raise GridnavError(f"{folder}: no such folder of photos")
    if config.poses:
        return _manifest_shots(folder, Path(config.poses), config, report), "manifest"
    if config.pattern:
        return _pattern_shots(folder, config, report), "pattern"
    if (folder / "info.txt").is_file() and (folder / "images").is_dir():
        return _info_shots(folder, config, report), "info"
    raise GridnavError(f"{folder}: cannot tell the layout: pass --pattern (names such as 3_4_90.jpg) or "
                       f"--poses poses.csv, or give a folder holding images/ and info.txt")


def _step(config, what):
    if not config.grid_step:
        raise GridnavError(f"{what} are in metres: pass --grid-step (the grid step α in metres)")
    return float(config.grid_step)


def _snap(config: ImportConfig, x: float, y: float, yaw_deg: float):
    """(cell, rotation, nominal error m, error deg) of a pose in metres and degrees."""
    step = _step(config, "poses")
    ox, oy = config.origin
    cell = (round((x - ox) / step), round((y - oy) / step))
    rotation = round(yaw_deg / 90.0) % 4
    error_m = math.hypot(x - (ox + cell[0] * step), y - (oy + cell[1] * step))
    error_deg = abs((yaw_deg - rotation * 90.0 + 180.0) % 360.0 - 180.0)
    return cell, rotation, error_m, error_deg


def _accept_snapped(config, report, name, x, y, yaw_deg) -> tuple | None:
    cell, rotation, error_m, error_deg = _snap(config, x, y, yaw_deg)
    tolerance = config.pos_tolerance if config.pos_tolerance is not None else config.grid_step / 4
    if error_m > tolerance:
        report.reject(name, f"pose beyond tolerance: {error_m:.3f} m from cell {cell} (tolerance {tolerance:g} m)")
        return None
    if error_deg > config.yaw_tolerance:
        report.reject(name, f"pose beyond tolerance: yaw {yaw_deg:.1f} deg is {error_deg:.1f} deg from "
                            f"rotation {rotation} ({rotation * 90} deg; tolerance {config.yaw_tolerance:g} deg)")
        return None
    return cell, rotation, error_m, error_deg


def _images(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def compile_pattern(pattern: str) -> re.Pattern:
    """A regex for a filename template: ``{x}``, ``{y}``, ``{yaw}`` (required) and ``{k}``; the rest literal."""
    parts = re.split(r"(\{[^}]*\})", pattern)
    regex, seen = "", set()
    for part in parts:
        if part.startswith("{") and part.endswith("}"):
            name = part[1:-1]
            if name not in ("x", "y", "yaw", "k") or name in seen:
                raise GridnavError(f"--pattern {pattern!r}: unknown or repeated placeholder {part} "
                                   f"(use {{x}}, {{y}}, {{yaw}} and optionally {{k}}, once each)")
            seen.add(name)
            regex += f"(?P<{name}>[^/]+?)"
        else:
            regex += re.escape(part)
    missing = {"x", "y", "yaw"} - seen
    if missing:
        raise GridnavError(f"--pattern {pattern!r} lacks {', '.join('{' + m + '}' for m in sorted(missing))}")
    return re.compile(regex + r"\Z", re.IGNORECASE)


def _pattern_shots(folder, config, report) -> list[Shot]:
    regex = compile_pattern(config.pattern)
    by_path = "/" in config.pattern
    shots = []
    for _order, path in enumerate(_images(folder)):
        name = path.relative_to(folder).as_posix()
        match = regex.match(name if by_path else path.name)
        if not match:
            report.reject(name, f"name not matching the pattern {config.pattern!r}")
            continue
        fields = match.groupdict()
        bad = [f"{key}={value!r}" for key, value in fields.items() if not re.fullmatch(NUMBER, value)]
        if bad:
            report.reject(name, f"non-numeric field {', '.join(bad)}")
            continue
        x, y, yaw = float(fields["x"]), float(fields["y"]), float(fields["yaw"])
        k = float(fields.get("k") or 0)
        if not all(math.isfinite(v) and abs(v) < 1e9 for v in (x, y, yaw, k)):
            report.reject(name, f"a field is out of range: x={fields['x']}, y={fields['y']}, yaw={fields['yaw']} "
                                f"(expected finite numbers below 1e9)")
            continue
        k = int(k)
        yaw_deg = yaw * 90.0 if config.yaw_units == "index" else yaw
        if config.units == "m":
            snapped = _accept_snapped(config, report, name, x, y, yaw_deg)
            if snapped is None:
                continue
            cell, rotation, error_m, error_deg = snapped
            pose = (x, y, math.radians(yaw_deg))
        else:
            if x != round(x) or y != round(y) or (config.yaw_units == "index" and yaw != round(yaw)):
                report.reject(name, f"x, y must be whole grid indices with --units cells, got {x:g}, {y:g}")
                continue
            cell = (int(x), int(y))
            rotation = round(yaw_deg / 90.0) % 4
            error_deg = abs((yaw_deg - rotation * 90.0 + 180.0) % 360.0 - 180.0)
            if error_deg > config.yaw_tolerance:
                report.reject(name, f"pose beyond tolerance: yaw {yaw_deg:g} deg is {error_deg:.1f} deg from "
                                    f"rotation {rotation} (tolerance {config.yaw_tolerance:g} deg)")
                continue
            error_m = 0.0
            step = float(config.grid_step)
            pose = (config.origin[0] + cell[0] * step, config.origin[1] + cell[1] * step, math.radians(yaw_deg))
        shots.append(Shot(path, name, cell, rotation, pose, error_m, error_deg, order=k))
    return shots


def _manifest_shots(folder, manifest: Path, config, report) -> list[Shot]:
    if not manifest.is_file():
        raise GridnavError(f"{manifest}: no such pose manifest")
    with text_file(manifest, "pose manifest") as stream:
        reader = csv.DictReader(stream)
        columns = [c.strip() for c in (reader.fieldnames or [])]
        missing = [c for c in ("image", "x", "y", "yaw") if c not in columns]
        if missing:
            raise GridnavError(f"{manifest}: the pose manifest lacks the column(s) {', '.join(missing)} "
                               f"(expected a header line: image,x,y,yaw)")
        report.warnings += [f"{manifest.name}: extra column {c!r} ignored" for c in columns
                            if c not in ("image", "x", "y", "yaw")]
        rows = [{k.strip(): (v if isinstance(v, str) else "").strip() for k, v in row.items() if isinstance(k, str)}
                for row in reader]
    shots = []
    for line, row in enumerate(rows, start=2):
        name = row["image"]
        bad = [f"{key}={row[key]!r}" for key in ("x", "y", "yaw") if not re.fullmatch(NUMBER, row[key])]
        if bad:
            report.reject(name or f"{manifest.name} line {line}", f"non-numeric field {', '.join(bad)} "
                                                                   f"({manifest.name} line {line})")
            continue
        path = folder / name
        if not path.is_file():
            report.reject(name, f"listed in {manifest.name} line {line} but not found in {folder}")
            continue
        x, y, yaw_deg = float(row["x"]), float(row["y"]), float(row["yaw"])
        if not all(math.isfinite(v) and abs(v) < 1e9 for v in (x, y, yaw_deg)):
            report.reject(name, f"a pose is out of range ({manifest.name} line {line}: x={row['x']}, y={row['y']}, "
                                f"yaw={row['yaw']}; expected finite numbers below 1e9)")
            continue
        snapped = _accept_snapped(config, report, name, x, y, yaw_deg)
        if snapped is None:
            continue
        cell, rotation, error_m, error_deg = snapped
        shots.append(Shot(path, name, cell, rotation, (x, y, math.radians(yaw_deg)), error_m, error_deg, order=line))
    return shots


def _info_shots(folder, config, report) -> list[Shot]:
    images = {}
    for path in _images(folder / "images"):
        if re.fullmatch(r"\d+", path.stem):
            images.setdefault(int(path.stem), path)
    shots = []
    for number, text in enumerate(read_text(folder / "info.txt", "info.txt").splitlines(), start=1):
        fields = text.replace(",", " ").split()
        if not fields or fields[0].startswith("#") or fields[0] == "index":
            continue
        where = f"info.txt line {number}"
        if len(fields) != len(INFO_COLUMNS):
            report.reject(where, f"expected {len(INFO_COLUMNS)} fields ({' '.join(INFO_COLUMNS)}), got {len(fields)}")
            continue
        bad = [f"{c}={v!r}" for c, v in zip(INFO_COLUMNS, fields) if not re.fullmatch(NUMBER, v)]
        if bad:
            report.reject(where, f"non-numeric field {', '.join(bad)}")
            continue
        value = dict(zip(INFO_COLUMNS, (float(v) for v in fields)))
        if not all(math.isfinite(v) and abs(v) < 1e9 for v in value.values()):
            report.reject(where, "a field is out of range (expected finite numbers below 1e9)")
            continue
        index = int(value["index"])
        path = images.get(index)
        if path is None:
            report.reject(where, f"no image {index} in images/ (expected images/{index}.jpg or .png)")
            continue
        cell = (int(value["grid_x"]), int(value["grid_y"]))
        rotation = int(value["grid_rot"]) % 4
        pose = (value["map_x"], value["map_y"], value["map_yaw"])
        error_m = error_deg = 0.0
        if config.grid_step:
            ox, oy = config.origin
            error_m = math.hypot(pose[0] - (ox + cell[0] * config.grid_step),
                                 pose[1] - (oy + cell[1] * config.grid_step))
            error_deg = abs((math.degrees(pose[2]) - rotation * 90.0 + 180.0) % 360.0 - 180.0)
        shots.append(Shot(path, path.relative_to(folder).as_posix(), cell, rotation, pose, error_m, error_deg,
                          order=index))
    return shots


# ---------------------------------------------------------------- images

def image_facts(data: bytes) -> tuple[str, list[str], str | None]:
    """(format, notes, problem) from a photo's bytes, without decoding it."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        if len(data) < 33 or b"IEND" not in data[-16:]:
            return "png", [], "truncated PNG (no IEND chunk at the end)"
        depth, colour = data[24], data[25]
        notes = []
        if depth == 16:
            notes.append("16-bit PNG scaled to 8 bits")
        if colour in (0, 4):
            notes.append("grayscale PNG converted to RGB")
        return "png", notes, None
    if data[:2] == b"\xff\xd8":
        if data.rstrip(b"\x00")[-2:] != b"\xff\xd9":
            return "jpeg", [], "truncated JPEG (no end-of-image marker)"
        orientation = _exif_orientation(data)
        notes = [f"turned upright by its EXIF orientation {orientation}"] if orientation not in (None, 1) else []
        return "jpeg", notes, None
    return "other", [], None


def _exif_orientation(data: bytes) -> int | None:
    """The EXIF orientation tag (1..8) of a JPEG, or None."""
    i = 2
    while i + 4 <= len(data) and data[i] == 0xFF:
        marker, length = data[i + 1], struct.unpack(">H", data[i + 2:i + 4])[0]
        if marker == 0xE1 and data[i + 4:i + 10] == b"Exif\x00\x00":
            tiff = data[i + 10:i + 2 + length]
            endian = "<" if tiff[:2] == b"II" else ">"
            try:
                offset = struct.unpack(endian + "I", tiff[4:8])[0]
                count = struct.unpack(endian + "H", tiff[offset:offset + 2])[0]
                for n in range(count):
                    entry = tiff[offset + 2 + 12 * n:offset + 14 + 12 * n]
                    if struct.unpack(endian + "H", entry[:2])[0] == 0x0112:
                        return struct.unpack(endian + "H", entry[8:10])[0]
            except struct.error:
                return None
            return None
        if marker in (0xDA, 0xD9):
            break
        i += 2 + length
    return None


#: Bytes read from the start of a photo to find its declared size.
HEADER_BYTES = 1 << 18


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) that a PNG or JPEG declares in its header, without decoding it; None
    for other formats or a header that cannot be read."""
    import simplejpeg

    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    if data[:2] == b"\xff\xd8":
        try:
            height, width, _, _ = simplejpeg.decode_jpeg_header(data)
        except ValueError:
            return None
        return width, height
    return None


def header_problem(head: bytes, max_pixels: int) -> tuple[tuple[int, int] | None, str | None]:
    """(declared size, problem) of a photo from the first bytes of its file: refuses an empty
    one, and one declaring more than ``max_pixels``, before anything decodes it."""
    if not head:
        return None, "empty file (0 bytes)"
    size = declared_size(head)
    if size is not None and size[0] * size[1] > max_pixels:
        return size, (f"declares {size[0]}x{size[1]} pixels, more than the limit of {max_pixels / 1e6:g} megapixels "
                      f"(raise it with --max-photo-megapixels if the photo is genuine)")
    return size, None


def upright_size(path: Path, max_pixels: int) -> tuple[int, int] | None:
    """The (width, height) a photo will have once decoded and turned upright, from its header
    (one read of its first bytes); None when the header does not say or the photo will be rejected."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(HEADER_BYTES)
    except OSError:
        return None
    size, problem = header_problem(head, max_pixels)
    if size is None or problem:
        return None
    return size[::-1] if head[:2] == b"\xff\xd8" and _exif_orientation(head) in (5, 6, 7, 8) else size


def decode(path: Path, max_pixels: int = 64_000_000):
    """(image RGB uint8, sha256, notes, problem) of one photo; image None when it is rejected.

    JPEGs are decoded by libjpeg-turbo (simplejpeg) in strict mode, so that data libjpeg
    calls corrupt (a truncated file re-terminated, a zeroed stretch) is rejected rather than
    stored with grey or smeared blocks; their EXIF orientation is applied here."""
    import cv2
    import simplejpeg

    try:
        data = path.read_bytes()
    except OSError as error:
        return None, None, [], f"unreadable ({error.strerror})"
    _, problem = header_problem(data, max_pixels)
    if problem:
        return None, None, [], problem
    digest = hashlib.sha256(data).hexdigest()
    kind, notes, problem = image_facts(data)
    if problem:
        return None, digest, notes, problem
    if kind == "jpeg":
        try:
            image = simplejpeg.decode_jpeg(data, colorspace="RGB", strict=True)
        except ValueError as error:
            return None, digest, notes, f"corrupt JPEG ({one_line(error)[:120]})"
        return _upright(image, _exif_orientation(data)), digest, notes, None
    try:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as error:  # OpenCV's own limits, such as its pixel-count cap
        return None, digest, notes, f"unreadable (OpenCV: {one_line(error)[-120:]})"
    if image is None:
        return None, digest, notes, "unreadable (not an image OpenCV can decode, or corrupt)"
    if image.shape[0] * image.shape[1] > max_pixels:
        return None, digest, notes, (f"{image.shape[1]}x{image.shape[0]} pixels, more than the limit of "
                                     f"{max_pixels / 1e6:g} megapixels (raise it with --max-photo-megapixels)")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB), digest, notes, None


def _upright(image: np.ndarray, orientation: int | None) -> np.ndarray:
    """Apply an EXIF orientation (1..8) to an (H, W, 3) image."""
    transforms = {
        2: lambda a: a[:, ::-1], 3: lambda a: a[::-1, ::-1], 4: lambda a: a[::-1],
        5: lambda a: a.transpose(1, 0, 2), 6: lambda a: np.rot90(a, -1),
        7: lambda a: np.rot90(a, 2).transpose(1, 0, 2), 8: lambda a: np.rot90(a, 1),
    }
    transform = transforms.get(orientation)
    return image if transform is None else np.ascontiguousarray(transform(image))


# ---------------------------------------------------------------- walls

def read_blocked(path) -> np.ndarray:
    """(M, 4) walls ``i0 j0 i1 j1`` from a text file, one per line ('#' comments)."""
    walls = []
    for number, text in enumerate(read_text(path, "blocked-moves file").splitlines(), start=1):
        text = text.split("#")[0].replace(",", " ").strip()
        if not text:
            continue
        try:
            values = [int(v) for v in text.split()]
        except ValueError:
            raise GridnavError(f"{path} line {number}: expected four integers i0 j0 i1 j1, got {text!r}") from None
        if len(values) != 4 or abs(values[0] - values[2]) + abs(values[1] - values[3]) != 1:
            raise GridnavError(f"{path} line {number}: a blocked move joins two adjacent cells: i0 j0 i1 j1, "
                               f"got {text!r}")
        walls.append(values)
    return np.array(walls, dtype=np.int64).reshape(-1, 4)


def read_occupancy(config: ImportConfig):
    """(raster uint8 255 free, origin (x, y), resolution) from a map_server YAML or an image."""
    import cv2
    import yaml

    path = Path(config.occupancy)
    negate, free_thresh, origin, resolution = 0, 0.196, config.occupancy_origin, config.occupancy_resolution
    image_path = path
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            meta = yaml.safe_load(read_text(path, "occupancy map YAML"))
            image_path = path.parent / meta["image"]
            resolution = float(meta["resolution"])
            if len(meta["origin"]) < 2:
                raise ValueError(f"origin {meta['origin']!r} has fewer than two numbers")
            origin = tuple(float(v) for v in meta["origin"][:2])
            negate = int(meta.get("negate", 0))
            free_thresh = float(meta.get("free_thresh", free_thresh))
        except (KeyError, TypeError, ValueError, OverflowError, yaml.YAMLError) as error:
            text = one_line(error)[:200]
            raise GridnavError(f"{path}: not a ROS map_server YAML (image, resolution, origin): {text}") from None
    elif resolution is None or origin is None:
        raise GridnavError(f"{path}: an occupancy image needs --occupancy-resolution and --occupancy-origin "
                           f"(or pass a map_server YAML)")
    if not (math.isfinite(resolution) and resolution > 0):
        raise GridnavError(f"{path}: the occupancy resolution must be a finite number of metres per pixel > 0, "
                           f"got {resolution}")
    low, high = OCCUPANCY_RESOLUTION_M
    if not low <= resolution <= high:
        raise GridnavError(f"{path}: an occupancy resolution of {resolution:g} m per pixel is outside "
                           f"{low:g}..{high:g} m (ROS maps use about 0.05); give the map's metres per pixel"
                           + (" (--occupancy-resolution)" if image_path == path else " (its YAML's resolution)"))
    if not all(math.isfinite(v) for v in origin):
        raise GridnavError(f"{path}: the occupancy origin must be two finite numbers (metres), got {origin}")
    gray = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise GridnavError(f"{image_path}: cannot read the occupancy image")
    occupied_probability = gray / 255.0 if negate else (255 - gray) / 255.0
    free = occupied_probability < free_thresh
    # map_server images have row 0 at the top (largest y); the schema's raster has row 0 at the origin
    return (np.flipud(free) * 255).astype(np.uint8), origin, resolution


def occupancy_walls(free: np.ndarray, origin_xy, step, raster, raster_origin, resolution) -> np.ndarray:
    """Walls between neighbouring cells whose straight segment crosses an occupied pixel."""
    rows, cols = raster.shape
    # two samples per pixel along a move, never more than the raster has pixels along a line
    samples = int(max(3, min(math.ceil(step / resolution) * 2 + 1, 2 * max(rows, cols) + 3)))
    walls = []
    for i, j in np.argwhere(free):
        for di, dj in ((1, 0), (0, 1)):
            a, b = (i, j), (i + di, j + dj)
            if b[0] >= free.shape[0] or b[1] >= free.shape[1] or not free[b]:
                continue
            t = np.linspace(0, 1, samples)
            x = origin_xy[0] + (a[0] + t * di) * step
            y = origin_xy[1] + (a[1] + t * dj) * step
            c = np.floor((x - raster_origin[0]) / resolution).astype(int)
            r = np.floor((y - raster_origin[1]) / resolution).astype(int)
            inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
            if (raster[r[inside], c[inside]] < 128).any():
                walls.append((a[0], a[1], b[0], b[1]))
    return np.array(walls, dtype=np.int64).reshape(-1, 4)


# ---------------------------------------------------------------- the import

def import_real(config: ImportConfig, echo=print, card=None) -> dict:
    """Import the photo folder into a grid file, with the dataset card ``card``, and write its
    coverage report; returns the report. The phases, in order: the shots and the checks that
    need no photo (:func:`_shots_checked`), the photos' reference size and transform
    (:func:`_reference`), decoding (:func:`decode_shots`), the states photographed
    (:func:`photographed_states`), the grid (:func:`_grid`), each state's views
    (:func:`view_order`), the file and its report written together (:func:`_write`)."""
    started = time.perf_counter()
    output = Path(config.output)
    report = Report()
    shots, layout, calibration = _shots_checked(config, report, output)
    max_pixels = int(config.max_photo_megapixels * 1e6)
    source_size, transform = _reference(config, shots, calibration, max_pixels)
    kept, images, hashes = decode_shots(config, shots, source_size, transform, calibration, max_pixels, report)
    by_state, missing, complete = photographed_states(kept)
    if missing and config.require_all_rotations:
        listed = "; ".join(f"cell {c}: {m}" for c, m in sorted(missing.items())[:5])
        raise GridnavError(f"{config.folder}: {len(missing)} photographed cells lack rotations ({listed}) and "
                           f"--require-all-rotations is set; nothing was written")
    if config.strict and report.rejected:
        first = report.rejected[0]
        raise GridnavError(f"{config.folder}: {len(report.rejected)} files rejected and --strict is set (first: "
                           f"{first['file']}: {first['reason']}); nothing was written")
    if not complete:
        _write_report(output, report, config, layout, None, missing, kept, [], [])
        raise GridnavError(f"{config.folder}: no valid state remains: no photographed cell has all four "
                           f"rotations ({len(kept)} photos accepted, {len(report.rejected)} rejected); "
                           f"nothing was written (the coverage report is in {_report_path(output)})")
    graph, low, origin_xy, occupancy, dropped = _grid(config, complete)
    step = float(config.grid_step)
    order = view_order(graph, by_state, kept, low, step)
    pose = np.column_stack([origin_xy[0] + graph.cell[:, 0] * step, origin_xy[1] + graph.cell[:, 1] * step,
                            graph.rotation * (np.pi / 2)]).astype(np.float32)
    fovy = (float(np.degrees(2 * np.arctan2(config.height / 2, transform.intrinsics[1, 1])))
            if calibration else float("nan"))
    camera = Camera(config.width, config.height, fovy, transform.intrinsics, float("nan"), bool(calibration))
    provenance = {
        "command": "gridnav import-real",
        "options": {key: provenance_path(value) if key in PATH_OPTIONS and value else str(value)
                    for key, value in vars(config).items()},
        "layout": layout, "images": len(kept), "images_sha256": hashlib.sha256(
            "".join(sorted(hashes.values())).encode()).hexdigest(),
        "inputs_sha256": {provenance_path(p): file_sha256(p) for p in (config.poses, config.calibration, config.blocked,
                                                           config.occupancy) if p},
        "grid_origin": list(origin_xy), "cells_without_all_rotations": len(missing),
        "cells_not_connected": len(dropped),
    }
    header = Header(env_name=config.env_name or Path(config.folder).resolve().name, source="real",
                    grid_step_m=step, cell=graph.cell, rotation=graph.rotation, pose=pose,
                    next_state=graph.next_state, camera=camera, num_views=max(len(o) for o in order),
                    noise=Noise("none"), provenance=provenance, occupancy=occupancy, card=card)
    result, used = _write(output, header, order, kept, images,
                          lambda used: _coverage(output, report, config, layout, graph, missing, kept,
                                                 [len(o) for o in order], used, dropped))
    seconds = time.perf_counter() - started
    echo(f"{output}: {result['states']} states ({result['cells']} cells), {len(used)} photos, "
         f"{len(report.rejected)} rejected, {len(missing)} cells lacking rotations, in {seconds:.1f} s; "
         f"coverage report {_report_path(output)}")
    for item in report.rejected[:20]:
        echo(f"  rejected {item['file']}: {item['reason']}")
    if len(report.rejected) > 20:
        echo(f"  ... and {len(report.rejected) - 20} more (see the report)")
    for warning in report.warnings:
        echo(f"  warning: {warning}")
    return result


def _shots_checked(config: ImportConfig, report: Report, output: Path):
    """(shots, layout, calibration): the shots the folder names, after every check that needs
    no photo decoded (the grid step, inputs not overwritten, the output writable, the span)."""
    if not config.grid_step or not (math.isfinite(config.grid_step) and config.grid_step > 0):
        raise GridnavError("pass --grid-step: the grid step α in metres at which the photos were taken "
                           f"(a finite number > 0, got {config.grid_step})")
    shots, layout = collect_shots(config, report)
    inputs = [shot.path for shot in shots] + [config.poses, config.calibration, config.blocked, config.occupancy,
                                             Path(config.folder) / "info.txt"]
    refuse_inputs(output, inputs)
    refuse_inputs(_report_path(output), inputs, "the coverage report beside -o")
    check_output(output)
    _check_span(config, shots)
    calibration = load_calibration(config.calibration) if config.calibration else None
    if calibration:
        report.warnings += [f"{Path(config.calibration).name}: {w}" for w in calibration.warnings]
    return shots, layout, calibration


def _reference(config: ImportConfig, shots, calibration, max_pixels: int):
    """(source size, transform): the photos' size is the most common one their headers declare
    (a single odd photo, however large, never becomes the reference), else the first photo's;
    the transform undistorts (with a calibration) and resizes to the output size."""
    with ThreadPoolExecutor(max(1, config.workers)) as pool:
        sizes = list(pool.map(lambda shot: upright_size(shot.path, max_pixels), shots))
    declared = Counter(size for size in sizes if size is not None)
    first = None
    if declared:
        common = declared.most_common(1)[0][0]
        first = (shots[sizes.index(common)], common)
    else:
        first = next(((shot, image.shape[1::-1]) for shot in shots
                      if (image := decode(shot.path, max_pixels)[0]) is not None), None)
    first_size = None if first is None else tuple(int(v) for v in first[1])
    if calibration and first_size and first_size != (calibration.width, calibration.height):
        raise GridnavError(f"{config.calibration}: the calibration is for {calibration.width}x{calibration.height} "
                           f"images but {first[0].name} is {first_size[0]}x{first_size[1]}; use the "
                           f"calibration of the camera that took the photos")
    source_size = (calibration.width, calibration.height) if calibration else first_size
    transform = ImageTransform(source_size, (config.width, config.height), calibration) if source_size else None
    return source_size, transform


def decode_shots(config: ImportConfig, shots, source_size, transform, calibration, max_pixels: int,
                 report: Report):
    """(kept shots, their images, name -> SHA-256): every shot decoded, undistorted and
    resized, both cores at once (OpenCV and libjpeg release the GIL); a photo that does not
    decode, has another size or repeats another's bytes is rejected in ``report``."""
    def process(shot):
        image, digest, notes, problem = decode(shot.path, max_pixels)
        if image is not None and (image.shape[1], image.shape[0]) != source_size:
            what = "the calibration's" if calibration else "the most common photo size"
            problem = (f"wrong size: {image.shape[1]}x{image.shape[0]}, expected {what} "
                       f"{source_size[0]}x{source_size[1]}")
            image = None
        return (transform(image) if image is not None else None), digest, notes, problem

    with ThreadPoolExecutor(max(1, config.workers)) as pool:
        results = list(pool.map(process, shots))
    kept, images, seen, hashes = [], [], {}, {}
    for shot, (image, digest, notes, problem) in zip(shots, results):
        if problem:
            report.reject(shot.name, problem)
            continue
        if digest in seen:
            report.reject(shot.name, f"duplicate of {seen[digest]} (same bytes)")
            continue
        seen[digest] = shot.name
        hashes[shot.name] = digest
        for note in notes:
            report.note(shot.name, note)
        kept.append(shot)
        images.append(image)
    return kept, images, hashes


def photographed_states(kept) -> tuple[dict, dict, list]:
    """(by_state, missing, complete) of the kept shots: (cell, rotation) -> the shots'
    indices; cell -> the rotations it lacks; the cells photographed at all four rotations,
    sorted (only those become states)."""
    by_state = defaultdict(list)
    for index, shot in enumerate(kept):
        by_state[(shot.cell, shot.rotation)].append(index)
    rotations = defaultdict(set)
    for cell, rotation in by_state:
        rotations[cell].add(rotation)
    missing = {cell: sorted({0, 1, 2, 3} - r) for cell, r in rotations.items() if len(r) < 4}
    complete = sorted(c for c, r in rotations.items() if len(r) == 4)
    return by_state, missing, complete


def _grid(config: ImportConfig, complete):
    """(graph, low, origin_xy, occupancy, dropped): the grid of the complete cells (indices
    from ``low``, their smallest cell), with the blocked moves and the occupancy map's walls;
    ``dropped``: the cells outside the largest connected part."""
    cells = np.array(complete)
    low = cells.min(axis=0)
    free = np.zeros(tuple(cells.max(axis=0) - low + 1), dtype=bool)
    free[tuple((cells - low).T)] = True
    step = float(config.grid_step)
    origin_xy = (config.origin[0] + low[0] * step, config.origin[1] + low[1] * step)
    walls = [np.empty((0, 4), dtype=np.int64)]
    if config.blocked:
        walls.append(read_blocked(config.blocked) - np.tile(low, 2))
    occupancy = None
    if config.occupancy:
        raster, raster_origin, resolution = read_occupancy(config)
        walls.append(occupancy_walls(free, origin_xy, step, raster, raster_origin, resolution))
        occupancy = Occupancy(raster, raster_origin, resolution)
    graph = build_grid(free, blocked=np.concatenate(walls))
    dropped = sorted(set(map(tuple, (cells - low).tolist())) - set(map(tuple, graph.cell.tolist())))
    return graph, low, origin_xy, occupancy, dropped


def view_order(graph, by_state: dict, kept, low, step: float) -> list[list[int]]:
    """Per state of ``graph``, the indices of its kept shots, best first: the smallest pose
    error (metres, plus a quarter turn counted as a grid step), then the input order, then the
    name."""
    return [sorted(by_state[(tuple(int(v) for v in c + low), int(r))],
                   key=lambda i: (kept[i].error_m + step * kept[i].error_deg / 90.0, kept[i].order, kept[i].name))
            for c, r in zip(graph.cell, graph.rotation)]


def _write(output: Path, header: Header, order, kept, images, coverage) -> tuple[dict, list]:
    """Write the grid file and its coverage report (``coverage(used shots)``), both or neither:
    the report is written before the grid file is published, so that a report that cannot be
    written (a full disk) leaves no grid file without its report. Returns (report, used shots)."""
    k, (h, w) = header.num_views, (header.camera.height, header.camera.width)
    used = []
    report_tmp = None
    try:
        with GridWriter(output, header) as writer:
            for s in range(header.num_states):
                views = np.zeros((1, k, h, w, 3), dtype=np.uint8)
                view_pose = np.repeat(header.pose[s:s + 1, None], k, axis=1)
                valid = np.zeros((1, k), dtype=bool)
                for slot, i in enumerate(order[s]):
                    views[0, slot] = images[i]
                    view_pose[0, slot] = kept[i].pose
                    valid[0, slot] = True
                    used.append(kept[i])
                writer.write_views(s, views, view_pose, valid)
            result = coverage(used)
            report_tmp = partial_path(_report_path(output))
            report_tmp.write_text(json.dumps(result, indent=2))
        publish(report_tmp, _report_path(output))
    except BaseException:
        if report_tmp is not None:
            discard(report_tmp)
        raise
    return result, used


def _check_span(config: ImportConfig, shots):
    """Refuse, before decoding anything, cells spread over more of the grid than ``max_cells``."""
    if not shots:
        return
    cells = np.array([shot.cell for shot in shots], dtype=np.int64)
    low = cells.min(axis=0)
    span = cells.max(axis=0) - low + 1
    if int(span[0]) * int(span[1]) > config.max_cells:
        far = shots[int(np.argmax(np.abs(cells - np.median(cells, axis=0)).sum(axis=1)))]
        raise GridnavError(f"{config.folder}: the photographed cells span {span[0]} x {span[1]} grid cells, more "
                           f"than the limit of {config.max_cells} ({far.name} at cell {far.cell} lies far from the "
                           f"others: check its pose, --units and --grid-step; or raise --max-cells)")


def _report_path(output: Path) -> Path:
    return output.with_name(output.stem + ".coverage.json")


def _write_report(output, report, config, layout, graph, missing, kept, shots_per_state, used, dropped=()):
    """The coverage report (:func:`_coverage`), written atomically beside ``output``."""
    result = _coverage(output, report, config, layout, graph, missing, kept, shots_per_state, used, dropped)
    with atomic_output(_report_path(output)) as tmp:
        tmp.write_text(json.dumps(result, indent=2))
    return result


def _coverage(output, report, config, layout, graph, missing, kept, shots_per_state, used, dropped=()) -> dict:
    """The coverage report: what was imported, what was left out and why."""

    def stats(values):
        if not values:
            return None
        return {"mean": float(np.mean(values)), "median": float(np.median(values)), "max": float(np.max(values))}

    result = {
        "folder": str(config.folder), "output": str(output), "layout": layout,
        "cells": 0 if graph is None else len(np.unique(graph.cell, axis=0)),
        "states": 0 if graph is None else graph.num_states,
        "photos_accepted": len(kept), "photos_used": len(used), "photos_rejected": len(report.rejected),
        "shots_per_state": {str(k): v for k, v in sorted(Counter(shots_per_state).items())},
        "missing_rotations": [{"cell": list(c), "rotations": m} for c, m in sorted(missing.items())],
        "cells_not_connected": [list(c) for c in dropped],
        "pose_error_m": stats([s.error_m for s in used]), "yaw_error_deg": stats([s.error_deg for s in used]),
        "rejected": report.rejected, "notes": report.notes, "warnings": report.warnings,
    }
    return result
