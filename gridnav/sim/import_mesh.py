"""``gridnav import-mesh``: an interior held as meshes into a self-contained MuJoCo scene folder
that ``render-scene``, ``preview``, ``drive`` and ``data`` take like a bundled scene.

Inputs (read with trimesh): glTF (``.glb``, ``.gltf`` with external or embedded buffers and
images), OBJ with its MTL files, PLY; a composed scene: Habitat's ``*.scene_instance.json``
(its stage and object configs found through the scene dataset's config, or by name beside
it) or a gridnav scene file (TOML, :func:`read_scene_file`).

The pipeline:

1. **Assets to parts.** Each asset's node graph is flattened with its transforms; its up axis
   (glTF is Y-up by its specification, MuJoCo Z-up; ``auto`` takes the smallest extent of a
   room-like asset, see :func:`up_axis`) and scale applied, then its placement in the scene.
   One part per primitive: its triangles, UVs, base colour and base-colour texture; a scan's
   vertex colours are baked into a palette texture (one texel per face colour).
2. **The floor.** The height with the most upward-facing area (:func:`floor_height`)
   becomes z = 0.
3. **Collision from the triangles, not from hulls** (MuJoCo collides a mesh as its convex hull,
   so a room shell would be a solid block). The surface is sampled finely and each sample in a
   height band above the floor marks its cell of a fine raster (:data:`BANDS`, ``resolution``
   metres); each band's occupied cells are merged into boxes, invisible (group 3) collision
   geoms spanning the band. Raster cells with no floor under them (outside an L-shaped room,
   holes) are blocked over every band. The visual meshes do not collide. The floor is an
   invisible plane at z = 0 over the floor's extent.
4. **The folder**: ``NAME.xml`` (meshes in ``meshes/``, PNG textures in ``textures/``, relative
   paths, ``inertia="shell"`` so open meshes compile, a pale sky where no wall closes the view),
   ``import.json`` (inputs and their
   SHA-256, options, parts, warnings, the free area against the floor's), written under a
   temporary name and renamed into place only after MuJoCo has compiled the scene.
"""

import json
import logging
import math
import os
import re
import shutil
import struct
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gridnav.errors import GridnavError, one_line
from gridnav.outputs import (
    check_output_folder,
    discard,
    file_sha256,
    output_folder,
    partial_path,
    provenance_path,
)
from gridnav.robot import DEFAULT_GRID_STEP_M, DEFAULT_ROBOT_HEIGHT_M, DEFAULT_ROBOT_RADIUS_M

#: Height bands above the floor (metres) whose occupancy becomes collision boxes: a robot of
#: any height up to the last band's top collides with what lies below its top, to a band.
BANDS = ((0.02, 0.1), (0.1, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, 2.0))
#: Triangles an import may hold unless raised with --max-triangles (the estimate is made
#: from the file's header before anything is decoded).
MAX_TRIANGLES = 2_000_000
#: Longest side of a stored texture (larger ones are resized); a texture declaring more than
#: this many pixels is refused before it is decoded.
TEXTURE_SIZE = 1024
MAX_TEXTURE_PIXELS = 64_000_000
MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")
#: Rotations from an asset's up axis to MuJoCo's Z-up (applied to column vectors).
UP = {"z": np.eye(3), "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])}
UNSUPPORTED_GLTF = {"KHR_draco_mesh_compression": "Draco", "EXT_meshopt_compression": "meshopt",
                    "KHR_mesh_quantization": "quantised"}


@dataclass
class Asset:
    """One mesh file placed in the scene: ``up`` (y, z or auto), uniform ``scale``, and the
    4x4 ``placement`` (metres, Z-up) applied after them; ``label`` names its class. ``kind``:
    ``object`` (one instance, one class), or ``stage`` / ``mesh`` (a room: each node an
    instance of its own, see :func:`part_labels`)."""

    path: Path
    up: str = "auto"
    scale: float = 1.0
    placement: np.ndarray = field(default_factory=lambda: np.eye(4))
    label: str | None = None
    instance: str = ""
    kind: str = "mesh"


@dataclass
class Part:
    """One primitive in the scene's frame: vertices (V, 3) float64, faces (F, 3) int64, uv
    (V, 2) or None, rgba (4,) float, image (a PIL image) or None."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None
    rgba: np.ndarray
    image: object = None
    label: str | None = None
    instance: str = ""
    node: str = ""


# ---------------------------------------------------------------- what to import

def assets_of(path, *, up: str = "auto", scale: float = 1.0, label: str | None = None) -> list[Asset]:
    """The assets a scene input names: a mesh file is itself; a Habitat scene instance or a
    gridnav scene file (TOML) lists its stage and objects."""
    path = Path(path)
    if not path.is_file():
        raise GridnavError(f"{path}: no such file")
    name = path.name.lower()
    if name.endswith(".scene_instance.json"):
        return habitat_assets(path)
    if path.suffix.lower() == ".toml":
        return read_scene_file(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise GridnavError(f"{path}: not a mesh or scene file gridnav reads (expected {', '.join(MESH_SUFFIXES)}, "
                           f"a Habitat .scene_instance.json or a gridnav scene .toml)")
    return [Asset(path, up=up, scale=scale, label=label, instance=_slug(path.stem), kind="mesh")]


def placement(translation=(0.0, 0.0, 0.0), *, yaw_deg: float | None = None, quaternion=None) -> np.ndarray:
    """4x4: a rotation (yaw about +z in degrees, or a unit quaternion w, x, y, z), then the translation."""
    matrix = np.eye(4)
    if quaternion is not None:
        matrix[:3, :3] = _quaternion_matrix(quaternion)
    elif yaw_deg:
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        matrix[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    matrix[:3, 3] = translation
    return matrix


def _quaternion_matrix(q) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not norm > 0:
        raise ValueError("a rotation quaternion must not be zero")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


SCENE_KEYS = {"stage": {"mesh", "up", "scale", "class"},
              "object": {"mesh", "up", "scale", "class", "translation", "yaw_deg", "quaternion", "name"}}


def read_scene_file(path) -> list[Asset]:
    """A gridnav scene file: ``[stage]`` (``mesh``, optional ``up``, ``scale``, ``class``) and
    ``[[objects]]`` (``mesh``, ``translation`` in metres in the scene's Z-up frame,
    ``yaw_deg`` or ``quaternion = [w, x, y, z]``, ``scale``, ``up``, ``class``, ``name``); mesh
    paths relative to the file. Unknown keys are refused."""
    path = Path(path)
    try:
        values = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise GridnavError(f"{path}: not a readable TOML scene file ({one_line(error)})") from None
    unknown = set(values) - {"stage", "objects"}
    if unknown:
        raise GridnavError(f"{path}: unknown key {sorted(unknown)[0]!r} (a scene file has [stage] and [[objects]])")
    entries = ([("stage", values["stage"])] if "stage" in values else []) + [
        ("object", entry) for entry in values.get("objects", [])]
    if not entries:
        raise GridnavError(f"{path}: names no mesh: give a [stage] or [[objects]] with a mesh")
    assets = []
    for index, (kind, entry) in enumerate(entries):
        where = "[stage]" if kind == "stage" else f"objects[{index - ('stage' in values)}]"
        if not isinstance(entry, dict) or "mesh" not in entry:
            raise GridnavError(f"{path}: {where} needs a mesh = \"FILE\"")
        bad = set(entry) - SCENE_KEYS[kind]
        if bad:
            raise GridnavError(f"{path}: {where} has an unknown key {sorted(bad)[0]!r} "
                               f"(known: {', '.join(sorted(SCENE_KEYS[kind]))})")
        mesh = (path.parent / str(entry["mesh"])).resolve()
        if not mesh.is_file():
            raise GridnavError(f"{path}: {where} names {entry['mesh']!r}, which is not a file beside it")
        try:
            place = placement(entry.get("translation", (0.0, 0.0, 0.0)), yaw_deg=entry.get("yaw_deg"),
                              quaternion=entry.get("quaternion"))
            scale = float(entry.get("scale", 1.0))
        except (TypeError, ValueError) as error:
            raise GridnavError(f"{path}: {where}: {one_line(error)}") from None
        up = str(entry.get("up", "auto"))
        if up not in ("auto", "y", "z"):
            raise GridnavError(f"{path}: {where}: up must be \"y\", \"z\" or \"auto\", got {up!r}")
        if not (math.isfinite(scale) and scale > 0) or not np.isfinite(place).all():
            raise GridnavError(f"{path}: {where}: scale, translation and rotation must be finite (scale > 0)")
        assets.append(Asset(mesh, up=up, scale=scale, placement=place, label=entry.get("class"),
                            instance=_slug(entry.get("name") or f"{kind}_{index}_{mesh.stem}"), kind=kind))
    return assets


def habitat_assets(path) -> list[Asset]:
    """The stage and objects of a Habitat scene instance, in gridnav's Z-up frame. Templates
    are resolved through the scene dataset config above the file (its ``template_handle``,
    ``original_file`` and attribute overrides), else as ``NAME.stage_config.json`` /
    ``NAME.object_config.json`` anywhere under the dataset folder. Habitat's world is Y-up;
    each asset's own ``up`` (default +Y) brings it into that world first."""
    path = Path(path)
    instance = _json(path)
    dataset, templates = _habitat_dataset(path)
    assets = []
    stage = instance.get("stage_instance")
    entries = ([("stage", stage)] if stage else []) + [("object", o) for o in instance.get("object_instances", [])]
    world = np.eye(4)
    world[:3, :3] = UP["y"]  # Habitat's Y-up world into Z-up
    for index, (kind, entry) in enumerate(entries):
        name = entry.get("template_name")
        if not name:
            raise GridnavError(f"{path}: {kind} instance {index} has no template_name")
        config_path, attributes = _habitat_template(path, dataset, templates, kind, name)
        asset = attributes.get("render_asset")
        if not asset:
            raise GridnavError(f"{config_path}: names no render_asset")
        mesh = (config_path.parent / asset).resolve()
        if not mesh.is_file():
            raise GridnavError(f"{config_path}: render_asset {asset!r} is not a file (looked at {mesh})")
        up = np.asarray(attributes.get("up", (0, 1, 0)), dtype=np.float64)
        scale = np.asarray(attributes.get("scale", (1, 1, 1)), dtype=np.float64) * float(
            attributes.get("units_to_meters", 1.0)) * float(entry.get("uniform_scale", 1.0))
        if not np.allclose(scale, scale[0]):
            raise GridnavError(f"{config_path}: a non-uniform scale {scale.tolist()} is not supported; "
                               "scale the asset in a mesh editor")
        if entry.get("non_uniform_scale") is not None:
            raise GridnavError(f"{path}: {kind} {name!r}: non_uniform_scale is not supported")
        local = np.eye(4)
        local[:3, :3] = _rotation_to_y(up)  # the asset's up to Habitat's +Y
        place = np.eye(4)
        if entry.get("rotation") is not None:
            place[:3, :3] = _quaternion_matrix(entry["rotation"])  # Habitat writes w, x, y, z
        place[:3, 3] = entry.get("translation", (0.0, 0.0, 0.0))
        semantic = attributes.get("semantic_class") or entry.get("semantic_class")
        assets.append(Asset(mesh, up="z", scale=float(scale[0]), placement=world @ place @ local,
                            label=semantic or (None if kind == "stage" else _slug(name)),
                            instance=_slug(f"{kind}_{index}_{name}"), kind=kind))
    if not assets:
        raise GridnavError(f"{path}: the scene instance places no stage and no object")
    return assets


def _rotation_to_y(up) -> np.ndarray:
    """The rotation taking the unit vector ``up`` to +Y (Habitat's up)."""
    up = up / np.linalg.norm(up)
    target = np.array([0.0, 1.0, 0.0])
    axis = np.cross(up, target)
    s, c = np.linalg.norm(axis), float(up @ target)
    if s < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _json(path: Path) -> dict:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise GridnavError(f"{path}: not a readable JSON file ({one_line(error)})") from None
    if not isinstance(value, dict):
        raise GridnavError(f"{path}: expected a JSON object")
    return value


def _habitat_dataset(path: Path):
    """(dataset config file, {(kind, handle): (config file or None, attribute overrides)}); the
    config file is None (and the folder above ``path``'s the dataset) where there is none."""
    for folder in [path.parent, *path.parents]:
        configs = sorted(folder.glob("*.scene_dataset_config.json"))
        if configs:
            templates = {}
            dataset = _json(configs[0])
            for kind, key in (("stage", "stages"), ("object", "objects")):
                for entry in (dataset.get(key) or {}).get("configs", []):
                    original = entry.get("original_file")
                    templates[(kind, entry.get("template_handle"))] = (
                        (folder / original).resolve() if original else None, entry.get("attributes", {}))
            return configs[0], templates
    return None, {}


def _habitat_template(path, dataset, templates, kind, name):
    """(config file, attributes) of a template: its file's, with the dataset config's overrides."""
    suffix = ".stage_config.json" if kind == "stage" else ".object_config.json"
    root = dataset.parent if dataset else path.parent.parent
    config_path, overrides = templates.get((kind, name), (None, {}))
    if config_path is None:
        found = sorted(root.rglob(Path(name).name + suffix)) if not overrides.get("render_asset") else []
        if found:
            config_path = found[0]
        elif overrides.get("render_asset"):
            return dataset, dict(overrides)  # a template the dataset config makes alone
        else:
            raise GridnavError(f"{path}: no {kind} template {name!r} (no {name}{suffix} under {root}, none in the "
                               "scene dataset config)")
    if not config_path.is_file():
        raise GridnavError(f"{path}: the {kind} template {name!r} names {config_path}, which is missing")
    return config_path, {**_json(config_path), **overrides}


# ---------------------------------------------------------------- reading the meshes

def estimate_triangles(path: Path) -> int:
    """Triangles the file declares, from its header or a text scan, before it is decoded.
    Refuses glTF compression extensions gridnav cannot decode."""
    suffix = path.suffix.lower()
    if suffix in (".glb", ".gltf"):
        gltf = _gltf_json(path)
        required = set(gltf.get("extensionsRequired", [])) | set(gltf.get("extensionsUsed", []))
        for extension, what in UNSUPPORTED_GLTF.items():
            if extension in required:
                raise GridnavError(f"{path}: uses {extension} ({what} mesh compression), which gridnav does not "
                                   f"decode; export the glTF without it (e.g. gltf-transform copy, or Blender with "
                                   f"compression off)")
        accessors = gltf.get("accessors", [])
        total = 0
        for mesh in gltf.get("meshes", []):
            for primitive in mesh.get("primitives", []):
                index = primitive.get("indices", primitive.get("attributes", {}).get("POSITION"))
                if isinstance(index, int) and 0 <= index < len(accessors):
                    total += int(accessors[index].get("count", 0)) // 3
        return total
    if suffix == ".ply":
        with open(path, "rb") as stream:
            head = stream.read(4096).decode("latin-1")
        match = re.search(r"element face (\d+)", head)
        return int(match[1]) if match else 0
    total = 0
    with open(path, "rb") as stream:
        for line in stream:
            if line.startswith(b"f "):
                total += max(1, len(line.split()) - 3)
    return total


def texture_headers(path: Path):
    """Yield (name, width, height) of every texture image a mesh file refers to, read from the
    image's header alone (never decoded): an OBJ's ``map_Kd`` files, a glTF's images (files, data
    URIs, or buffer views of a GLB's binary chunk). Images that cannot be read are left to the
    loader (a missing file is warned about there)."""
    import base64
    import io

    from PIL import Image

    suffix = path.suffix.lower()
    sources = []
    if suffix == ".obj":
        sources = [(name, path.parent / name) for name in _mtl_textures(path)]
    elif suffix in (".glb", ".gltf"):
        gltf = _gltf_json(path)
        views = gltf.get("bufferViews", [])
        for index, image in enumerate(gltf.get("images", [])):
            uri, view = image.get("uri"), image.get("bufferView")
            if isinstance(uri, str) and uri.startswith("data:") and "," in uri:
                sources.append((f"image {index}", io.BytesIO(base64.b64decode(uri.split(",", 1)[1] + "=="))))
            elif isinstance(uri, str):
                sources.append((uri, path.parent / uri))
            elif suffix == ".glb" and isinstance(view, int) and 0 <= view < len(views):
                start = int(views[view].get("byteOffset", 0))
                sources.append((f"image {index}", io.BytesIO(_glb_binary(path, start, int(views[view]["byteLength"])))))
    limit, Image.MAX_IMAGE_PIXELS = Image.MAX_IMAGE_PIXELS, None  # the size is read here, not the pixels
    try:
        for name, source in sources:
            try:
                with Image.open(source) as image:
                    yield name, *image.size
            except (OSError, ValueError, SyntaxError):
                continue
    finally:
        Image.MAX_IMAGE_PIXELS = limit


def _glb_binary(path: Path, start: int, length: int) -> bytes:
    """``length`` bytes from ``start`` of a GLB's binary chunk (the one after its JSON chunk)."""
    with open(path, "rb") as stream:
        stream.seek(12)
        json_length, _ = struct.unpack("<II", stream.read(8))
        stream.seek(12 + 8 + json_length + 8 + start)
        return stream.read(min(length, 1 << 28))


def _mtl_libraries(obj: Path) -> list[str]:
    """The MTL files an OBJ names (``mtllib``), relative to its folder."""
    try:
        with open(obj, "rb") as stream:
            return [line.split(None, 1)[1].decode("utf-8", "replace").strip() for line in stream
                    if line.startswith(b"mtllib ") and len(line.split(None, 1)) == 2]
    except OSError:
        return []


def _mtl_textures(obj: Path) -> list[str]:
    """The ``map_Kd`` files the MTL files of an OBJ name, relative to the OBJ's folder."""
    names = []
    try:
        for library in _mtl_libraries(obj):
            for line in (obj.parent / library).read_text(encoding="utf-8", errors="replace").splitlines():
                fields = line.split()
                if len(fields) >= 2 and fields[0] == "map_Kd":
                    texture = fields[-1] if fields[1].startswith("-") else line.split(None, 1)[1].strip()
                    names.append(str(Path(library).parent / texture))
    except OSError:
        return names
    return names


def _gltf_json(path: Path) -> dict:
    data = path.read_bytes()[:1 << 26] if path.suffix.lower() == ".gltf" else None
    try:
        if data is not None:
            return json.loads(data.decode("utf-8"))
        with open(path, "rb") as stream:
            magic, _, _ = struct.unpack("<4sII", stream.read(12))
            length, kind = struct.unpack("<II", stream.read(8))
            if magic != b"glTF" or kind != 0x4E4F534A:
                raise ValueError("not a binary glTF (no glTF header and JSON chunk)")
            return json.loads(stream.read(length).decode("utf-8"))
    except (struct.error, ValueError, UnicodeDecodeError) as error:
        raise GridnavError(f"{path}: not a readable glTF file ({one_line(error)})") from None


class _Warnings(logging.Handler):
    """trimesh's warnings while one file loads (a texture it could not decode, ...)."""

    def __init__(self):
        super().__init__(logging.WARNING)
        self.lines = []

    def emit(self, record):
        self.lines.append(one_line(record.getMessage())[:200])


def load_parts(asset: Asset, *, texture_size: int = TEXTURE_SIZE, warn=print) -> list[Part]:
    """The primitives of one asset in the scene's Z-up frame (see the module docstring)."""
    import trimesh

    handler = _Warnings()
    log = logging.getLogger("trimesh")
    log.addHandler(handler)
    try:
        scene = trimesh.load(str(asset.path), force="scene", process=False)
    except Exception as error:  # trimesh raises many kinds for a file it cannot parse
        raise GridnavError(f"{asset.path}: trimesh cannot read it ({type(error).__name__}: "
                           f"{one_line(error)[:200]})") from None
    finally:
        log.removeHandler(handler)
    alphas, missing = read_mtl(asset.path) if asset.path.suffix.lower() == ".obj" else ({}, [])
    for name in dict.fromkeys(missing + missing_gltf_images(asset.path)):
        warn(f"{asset.path.name}: names {name!r}, which is missing; the base colour is used instead")
    for line in dict.fromkeys(handler.lines):
        warn(f"{asset.path.name}: trimesh: {line}")
    up = asset.up if asset.up != "auto" else up_axis(asset.path, scene)
    frame = np.eye(4)
    frame[:3, :3] = UP[up] * asset.scale
    frame = asset.placement @ frame
    parts = []
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        geometry = scene.geometry[name]
        if not hasattr(geometry, "faces") or len(geometry.faces) == 0:
            continue  # points or paths: nothing to render or collide with
        vertices = np.asarray(geometry.vertices, dtype=np.float64)
        faces = np.asarray(geometry.faces, dtype=np.int64)
        if not np.isfinite(vertices).all():
            raise GridnavError(f"{asset.path}: {node} has vertices that are not finite (NaN or infinite)")
        world = frame @ np.asarray(transform, dtype=np.float64)
        vertices = vertices @ world[:3, :3].T + world[:3, 3]
        if np.linalg.det(world[:3, :3]) < 0:  # a mirroring transform: keep the faces' winding outward
            faces = faces[:, ::-1]
        uv, rgba, image = _appearance(geometry, asset, texture_size)
        material_name = getattr(getattr(geometry.visual, "material", None), "name", None)
        if material_name in alphas:
            rgba = np.append(rgba[:3], alphas[material_name])
        if uv is None and getattr(geometry.visual, "kind", None) == "vertex":
            vertices, faces, uv, image = _bake_vertex_colours(vertices, faces, geometry.visual.vertex_colors)
            rgba = np.ones(4)
        if uv is None:  # texture coordinates for a texture randomisation may put on it (unused otherwise)
            uv = planar_uv(vertices, faces)
        name = _slug(f"{asset.instance}_{node}")
        parts.append(Part(name, vertices, faces, uv, rgba, image, asset.label,
                          asset.instance if asset.kind == "object" else name, str(node)))
    if not parts:
        raise GridnavError(f"{asset.path}: holds no triangles (no mesh with faces)")
    return parts


def read_mtl(obj: Path) -> tuple[dict[str, float], list[str]]:
    """(material name -> opacity, missing textures) of the MTL files an OBJ names: ``d``, or
    ``Tr`` = 1 − d, for the materials that set one (trimesh keeps ``Kd`` but not these), and
    the ``map_Kd`` files that are not there (trimesh drops them without a word). ``d`` wins
    over ``Tr``; ``Tr 1`` alone, which would make the material invisible, is read as opaque:
    MeshLab and other exporters write it for an opaque material (``Tr`` taken as ``d``)."""
    opacity, missing, seen_d = {}, [], set()
    for name in _mtl_libraries(obj):
        current = None
        try:
            text = (obj.parent / name).read_text(encoding="utf-8", errors="replace")
        except OSError:
            missing.append(name)
            continue
        for line in text.splitlines():
            fields = line.split()
            if len(fields) >= 2 and fields[0] == "newmtl":
                current = line.split(None, 1)[1].strip()
            elif len(fields) >= 2 and current and fields[0] in ("d", "Tr"):
                try:
                    value = float(fields[-1])
                except ValueError:
                    continue
                if not math.isfinite(value) or (fields[0] == "Tr" and (current in seen_d or value >= 1.0)):
                    continue
                opacity[current] = min(1.0, max(0.0, value if fields[0] == "d" else 1.0 - value))
                if fields[0] == "d":
                    seen_d.add(current)
    return opacity, missing + [texture for texture in _mtl_textures(obj) if not (obj.parent / texture).is_file()]


def missing_gltf_images(path: Path) -> list[str]:
    """The image files a ``.gltf`` names that are not beside it (embedded images are never missing)."""
    if path.suffix.lower() != ".gltf":
        return []
    return [image["uri"] for image in _gltf_json(path).get("images", [])
            if isinstance(image.get("uri"), str) and not image["uri"].startswith("data:")
            and not (path.parent / image["uri"]).is_file()]


def up_axis(path: Path, scene) -> str:
    """``y`` for glTF and OBJ (their usual export), ``z`` for PLY scans, unless the asset is
    room-like (its smallest extent under half its others), when the smallest extent is up."""
    extent = np.ptp(np.asarray(scene.bounds, dtype=np.float64), axis=0)
    smallest = int(np.argmin(extent))
    if smallest in (1, 2) and extent[smallest] < 0.5 * np.delete(extent, smallest).min():
        return "yz"[smallest - 1]
    return "z" if path.suffix.lower() == ".ply" else "y"


def _appearance(geometry, asset, texture_size):
    """(uv or None, rgba, PIL image or None) of a primitive: base colour factor and texture."""
    visual = geometry.visual
    rgba = np.array([0.7, 0.7, 0.7, 1.0])
    material = getattr(visual, "material", None)
    image = None
    if material is not None:
        factor = getattr(material, "baseColorFactor", None)
        if factor is None:
            factor = getattr(material, "diffuse", None)
        if factor is not None:
            factor = np.asarray(factor, dtype=np.float64).reshape(-1)
            rgba = (factor / 255.0 if factor.max() > 1.0 else factor)[:4] if len(factor) >= 3 else rgba
            if len(rgba) == 3:
                rgba = np.append(rgba, 1.0)
        image = getattr(material, "baseColorTexture", None) or getattr(material, "image", None)
    uv = getattr(visual, "uv", None)
    if image is not None and uv is None:
        image = None
    if image is not None:
        width, height = image.size
        if width * height > MAX_TEXTURE_PIXELS:
            raise GridnavError(f"{asset.path}: a texture of {width} x {height} pixels is more than gridnav stores "
                               f"({MAX_TEXTURE_PIXELS:,}); resize it in an image editor")
        if max(width, height) > texture_size:
            factor = texture_size / max(width, height)
            image = image.resize((max(1, round(width * factor)), max(1, round(height * factor))))
    return (None if uv is None else np.asarray(uv, dtype=np.float64)), rgba, image


def planar_uv(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 2) texture coordinates in metres: each vertex projected along the dominant axis of its
    normal (the area-weighted mean of its faces'), a box mapping that tiles a texture evenly on
    walls and floors (``render-scene --randomize textures`` relies on it)."""
    triangles = vertices[faces]
    face_normal = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normal = np.zeros_like(vertices)
    for corner in range(3):
        np.add.at(normal, faces[:, corner], face_normal)
    axis = np.abs(normal).argmax(axis=1)
    plane = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # x-facing: (y, z); y-facing: (x, z); z-facing: (x, y)
    return np.take_along_axis(vertices, plane, axis=1)


def _bake_vertex_colours(vertices, faces, colours):
    """A scan's vertex colours as a palette texture: each face's mean colour one texel, the
    face's three (unshared) vertices mapped to that texel's centre."""
    from PIL import Image

    colours = np.asarray(colours, dtype=np.float64)[:, :3]
    face_colour = np.rint(colours[faces].mean(axis=1)).astype(np.uint8)
    palette, index = np.unique(face_colour, axis=0, return_inverse=True)
    if len(palette) > 4096 * 4096:  # too many to store one texel each: 5 bits a channel
        face_colour = (face_colour >> 3) << 3
        palette, index = np.unique(face_colour, axis=0, return_inverse=True)
    side = max(1, math.ceil(math.sqrt(len(palette))))
    texels = np.zeros((side * side, 3), np.uint8)
    texels[:len(palette)] = palette
    image = Image.fromarray(texels.reshape(side, side, 3)[::-1])  # row 0 of the array is the top (v = 1)
    u = (index.reshape(-1) % side + 0.5) / side
    v = (index.reshape(-1) // side + 0.5) / side
    uv = np.repeat(np.column_stack([u, v]), 3, axis=0)
    return vertices[faces].reshape(-1, 3), np.arange(3 * len(faces)).reshape(-1, 3), uv, image


# ---------------------------------------------------------------- the floor and the collision

def floor_height(parts, *, resolution: float = 0.02) -> float:
    """The height (to ``resolution``) with the most upward-facing triangle area: a room's floor
    outweighs every table top and shelf in it; the scene's lowest point when nothing faces up."""
    tri = np.concatenate([p.vertices[p.faces] for p in parts])
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(normal, axis=1) / 2
    up = (normal[:, 2] > 0.9 * 2 * area) & (area > 0)
    low = float(tri[..., 2].min())
    if not up.any():
        return low
    z, weight = tri[up][:, :, 2].mean(axis=1), area[up]
    bins = np.floor((z - low) / resolution).astype(np.int64)
    best = int(np.argmax(np.bincount(bins, weights=weight)))
    near = np.abs(bins - best) <= 1  # the level itself: the area-weighted height of its bin and neighbours'
    return float(np.average(z[near], weights=weight[near]))


def _levels(parts, sign: int, low: float, resolution: float):
    """(bins, area per bin): the horizontal triangles facing up (``sign`` 1) or down (-1), per
    part, binned by height from ``low``."""
    out = []
    for part in parts:
        tri = part.vertices[part.faces]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area = np.linalg.norm(normal, axis=1) / 2
        facing = (sign * normal[:, 2] > 0.9 * 2 * area) & (area > 0)
        out.append((np.floor((tri[facing][:, :, 2].mean(axis=1) - low) / resolution).astype(np.int64), area[facing]))
    return out


def turn_inverted(parts, *, resolution: float = 0.02, warn=print) -> list[str]:
    """Turn the faces of a room shell whose normals point outward (MuJoCo draws front faces
    only: from inside, its walls would be invisible and its ceiling the floor). Told by its
    shape: the level with the most upward-facing area (:func:`floor_height`) is the scene's
    top, and a level at least 1 m lower holds at least half as much area facing down, both in
    the same part. Returns the names of the parts turned (each warned about in one line)."""
    tri = np.concatenate([p.vertices[p.faces] for p in parts])
    low, top = float(tri[..., 2].min()), float(tri[..., 2].max())
    ceiling = floor_height(parts, resolution=resolution)
    if top - ceiling > 0.3:
        return []
    up, down = _levels(parts, 1, low, resolution), _levels(parts, -1, low, resolution)
    at = int(np.floor((ceiling - low) / resolution))
    turned = []
    for part, (up_bins, up_area), (down_bins, down_area) in zip(parts, up, down):
        above = up_area[np.abs(up_bins - at) <= 1].sum()
        below = down_bins[down_bins < at - 1.0 / resolution]
        if above < 0.5 or not len(below):
            continue
        lowest = np.bincount(below, weights=down_area[down_bins < at - 1.0 / resolution])
        if lowest.max() >= 0.5 * above:
            part.faces = part.faces[:, ::-1].copy()
            turned.append(part.name)
            warn(f"{part.name}: its normals point out of the room (the floor faces down): its faces were turned")
    return turned


def surface_points(triangles: np.ndarray, spacing: float) -> np.ndarray:
    """(P, 3) points covering the triangles (T, 3, 3) at most ``spacing`` apart: a barycentric
    lattice per triangle, as fine as its longest edge needs."""
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
    steps = np.clip(np.ceil(edges / spacing), 1, 2000).astype(np.int64)
    points = []
    for n in np.unique(steps):
        chosen = triangles[steps == n]
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        inside = i + j <= n
        a, b = i[inside] / n, j[inside] / n
        origin, e1, e2 = chosen[:, 0], chosen[:, 1] - chosen[:, 0], chosen[:, 2] - chosen[:, 0]
        lattice = origin[:, None] + a[None, :, None] * e1[:, None] + b[None, :, None] * e2[:, None]
        points.append(lattice.reshape(-1, 3))
    return np.concatenate(points) if points else np.zeros((0, 3))


def occupancy(parts, lo, shape, resolution: float):
    """(bands, floor): per height band of :data:`BANDS`, (nx, ny) bool of the raster cells
    holding any surface sample in it; and the cells with floor under them (an upward-facing
    surface within 5 cm of z = 0)."""
    bands = np.zeros((len(BANDS), *shape), dtype=bool)
    floor = np.zeros(shape, dtype=bool)
    for part in parts:
        tri = part.vertices[part.faces]
        for start in range(0, len(tri), 20000):
            chunk = tri[start:start + 20000]
            points = surface_points(chunk, resolution / 2)
            cells = np.floor((points[:, :2] - lo) / resolution).astype(np.int64)
            ok = (cells >= 0).all(axis=1) & (cells[:, 0] < shape[0]) & (cells[:, 1] < shape[1])
            for b, (bottom, top) in enumerate(BANDS):
                inside = ok & (points[:, 2] >= bottom) & (points[:, 2] < top)
                bands[b][cells[inside, 0], cells[inside, 1]] = True
            flat, _ = floor_triangles(chunk)
            if flat.any():
                points = surface_points(chunk[flat], resolution / 2)
                cells = np.floor((points[:, :2] - lo) / resolution).astype(np.int64)
                ok = (cells >= 0).all(axis=1) & (cells[:, 0] < shape[0]) & (cells[:, 1] < shape[1])
                floor[cells[ok, 0], cells[ok, 1]] = True
    return bands, floor


def floor_triangles(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mask, normals) of triangles (T, 3, 3) that are floor: facing up and within 5 cm of z = 0
    (normals unnormalised: twice the triangle's area long)."""
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return (normal[:, 2] > 0.9 * np.linalg.norm(normal, axis=1)) & (np.abs(tri[..., 2]).max(axis=1) < 0.05), normal


def areas(parts, bands, floor, resolution: float, *, robot_radius: float = DEFAULT_ROBOT_RADIUS_M,
          robot_height: float = DEFAULT_ROBOT_HEIGHT_M) -> dict:
    """The floor's area two ways and what of it a robot has (m²): ``floor_mesh_m2``, the
    floor's own triangles (upward-facing, within 5 cm of z = 0, projected); ``floor_m2``, the
    raster's floor cells; ``free_m2``, those with nothing in a band below ``robot_height``, in
    the largest connected region (the inside of a closed crate is no floor a robot reaches);
    ``standable_m2``, the cells of that region at least ``robot_radius`` from anything else
    (where the robot's centre can be: what render-scene's free cells sample)."""
    import cv2

    floor_mesh = 0.0
    for part in parts:
        flat, normal = floor_triangles(part.vertices[part.faces])
        floor_mesh += float(normal[flat, 2].sum() / 2)
    below = [b for b, (bottom, _top) in enumerate(BANDS) if bottom < robot_height]
    free = _largest_region(floor & ~bands[below].any(axis=0))
    padded = np.pad(free, 1).astype(np.uint8)  # the raster's edge is not free either
    distance = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1] * resolution
    standable = _largest_region(distance > robot_radius)
    return {"floor_mesh_m2": floor_mesh, "floor_m2": float(floor.sum() * resolution ** 2),
            "free_m2": float(free.sum() * resolution ** 2),
            "standable_m2": float(standable.sum() * resolution ** 2),
            "robot_radius_m": robot_radius, "robot_height_m": robot_height}


def _largest_region(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected region of a boolean raster (empty where it has none)."""
    import cv2

    count, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4)
    if count <= 1:
        return np.zeros_like(mask)
    sizes = np.bincount(labels.ravel(), minlength=count)
    sizes[0] = 0
    return labels == int(np.argmax(sizes))


def rectangles(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Boxes (i0, j0, i1, j1), inclusive, covering exactly the True cells of ``mask``: runs
    along i in each row j, merged with the same run in the following rows."""
    open_runs, boxes = {}, []
    for j in range(mask.shape[1]):
        column = np.concatenate([[False], mask[:, j], [False]])
        edges = np.flatnonzero(np.diff(column.astype(np.int8)))
        runs = set(zip(edges[::2], edges[1::2] - 1))
        for run in list(open_runs):
            if run not in runs:
                boxes.append((run[0], open_runs.pop(run), run[1], j - 1))
        for run in runs:
            open_runs.setdefault(run, j)
    boxes += [(run[0], start, run[1], mask.shape[1] - 1) for run, start in open_runs.items()]
    return sorted(boxes)


# ---------------------------------------------------------------- writing the folder

@dataclass
class ImportMeshConfig:
    """Options of ``gridnav import-mesh`` (saved in the folder's import.json)."""

    input: str
    output: str
    name: str | None = None
    up: str = "auto"                    # y | z | auto (see up_axis); a scene file's assets say their own
    scale: float = 1.0
    label: str | None = None            # the class of a single mesh
    classes: str | None = None          # a class mapping file (read_classes)
    grid_step: float = DEFAULT_GRID_STEP_M
    resolution: float = 0.05            # metres per cell of the collision raster
    texture_size: int = TEXTURE_SIZE
    max_triangles: int = MAX_TRIANGLES


def read_classes(path) -> dict[str, str]:
    """A class mapping file (TOML): ``[classes]`` of ``"PATTERN" = "CLASS"``, shell-style
    patterns (``*``, ``?``, ``[...]``, case-insensitive) matched against each part's node name
    and instance name; the first matching pattern, in the file's order, wins."""
    path = Path(path)
    try:
        values = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as error:
        raise GridnavError(f"{path}: not a readable TOML class mapping ({one_line(error)})") from None
    unknown = set(values) - {"classes"}
    if unknown or not isinstance(values.get("classes"), dict):
        raise GridnavError(f"{path}: a class mapping holds one table, [classes], of \"PATTERN\" = \"CLASS\" lines"
                           + (f" (unknown key {sorted(unknown)[0]!r})" if unknown else ""))
    bad = [key for key, value in values["classes"].items() if not isinstance(value, str) or not value.strip()]
    if bad:
        raise GridnavError(f"{path}: [classes] {bad[0]!r} must name a class (a non-empty string)")
    return {key: value.strip() for key, value in values["classes"].items()}


def part_labels(parts, classes: dict[str, str]):
    """Give every part a class: the mapping's first pattern that matches its node or instance
    name, else its asset's class (a scene file's ``class``, Habitat's ``semantic_class`` or
    template, ``--class``), else its node's name without a trailing number (``Cube.003`` ->
    ``cube``, ``chair_02`` -> ``chair``)."""
    import fnmatch

    from gridnav.sim.labels import class_from_name  # the rule render-scene uses for an MJCF without classes

    for part in parts:
        names = [part.node.lower(), part.instance.lower()]
        match = next((label for pattern, label in classes.items()
                      if any(fnmatch.fnmatchcase(name, pattern.lower()) for name in names)), None)
        part.label = match or part.label or class_from_name(part.node).strip().lower()


def import_mesh(config: ImportMeshConfig, echo=print) -> dict:
    """Import ``config.input`` into the scene folder ``config.output`` (see the module
    docstring); returns what import.json records."""
    out = Path(config.output)
    source = Path(config.input)
    if out.resolve() in (source.resolve().parent, *source.resolve().parents):
        raise GridnavError(f"{out}: holds the input {source}; pass an -o outside the input's folder")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise GridnavError(f"{out}: exists and is not an empty folder; pass another -o (nothing is replaced)")
    check_output_folder(out.parent)  # made below, when the folder is written (a refusal makes none)
    for name, value, low in (("--scale", config.scale, 0), ("--grid-step", config.grid_step, 0),
                             ("--resolution", config.resolution, 0)):
        if not (math.isfinite(value) and value > low):
            raise GridnavError(f"{name} must be a finite number > 0, got {value}")
    classes = read_classes(config.classes) if config.classes else {}
    assets = assets_of(source, up=config.up, scale=config.scale, label=config.label)
    total = sum(estimate_triangles(a.path) for a in assets)
    if total > config.max_triangles:
        raise GridnavError(f"{source}: about {total:,} triangles, more than the limit of {config.max_triangles:,} "
                           f"(simplify the mesh, or raise the limit with --max-triangles)")
    for asset in assets:
        for name, width, height in texture_headers(asset.path):
            if width * height > MAX_TEXTURE_PIXELS:
                raise GridnavError(f"{asset.path}: its texture {name} is {width:,} x {height:,} pixels, more than "
                                   f"gridnav decodes ({MAX_TEXTURE_PIXELS:,}); resize it in an image editor")
    warnings = []

    def warn(line):
        warnings.append(line)
        echo(f"  warning: {line}")

    parts = [part for asset in assets for part in load_parts(asset, texture_size=config.texture_size, warn=warn)]
    part_labels(parts, classes)
    turn_inverted(parts, warn=warn)
    floor_z = floor_height(parts)
    for part in parts:
        part.vertices = part.vertices - [0.0, 0.0, floor_z]
    names = _unique([p.name for p in parts])
    for part, name in zip(parts, names):
        part.name = name
    scene_name = _slug(config.name or source.name.split(".")[0])
    with output_folder(out.parent):
        result = _publish_folder(out, scene_name, parts, config, floor_z, assets, source, warnings)
    echo(f"{out / (scene_name + '.xml')}: {len(parts)} parts, {result['triangles']:,} triangles, "
         f"{result['collision_boxes']} collision boxes; floor {result['floor_m2']:.1f} m² at z = {floor_z:.3f} of "
         f"the input (its triangles: {result['floor_mesh_m2']:.1f} m²), {result['free_m2']:.1f} m² free below "
         f"{result['robot_height_m']:g} m, {result['standable_m2']:.1f} m² where a robot of radius "
         f"{result['robot_radius_m']:g} m stands; render it with gridnav render-scene {out / (scene_name + '.xml')}")
    return result


def _publish_folder(out, scene_name, parts, config, floor_z, assets, source, warnings) -> dict:
    """Write the folder under a temporary name beside ``out``, check that MuJoCo compiles it,
    and rename it into place; on any failure nothing is left."""
    tmp = partial_path(out)
    try:
        tmp.mkdir()
        result = _write_folder(tmp, scene_name, parts, config, floor_z)
        from gridnav.sim.scene import load_model  # MuJoCo: only to check the result compiles

        load_model(tmp / f"{scene_name}.xml")
        result.update(inputs={provenance_path(a.path): file_sha256(a.path) for a in assets},
                      input=provenance_path(source),
                      options={k: provenance_path(v) if k == "classes" and v else v for k, v in vars(config).items()
                               if k not in ("input", "output")},
                      triangles=int(sum(len(p.faces) for p in parts)), warnings=warnings)
        (tmp / "import.json").write_text(json.dumps(result, indent=2))
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        discard(tmp)
        raise
    return result


def _write_folder(folder: Path, scene_name: str, parts, config, floor_z) -> dict:
    (folder / "meshes").mkdir()
    (folder / "textures").mkdir()
    assets, geoms = [], []
    for part in parts:
        _write_obj(folder / "meshes" / f"{part.name}.obj", part)
        assets.append(f'    <mesh name="{part.name}" file="{part.name}.obj" inertia="shell"/>')
        material = f'rgba="{" ".join(f"{v:.4g}" for v in part.rgba)}" specular="0.1"'
        if part.image is not None:
            part.image.convert("RGBA" if part.rgba[3] < 1 or part.image.mode in ("RGBA", "LA") else "RGB").save(
                folder / "textures" / f"{part.name}.png")
            assets.append(f'    <texture name="{part.name}" type="2d" file="{part.name}.png"/>')
            material += f' texture="{part.name}"'
        assets.append(f'    <material name="{part.name}" {material}/>')
        geoms.append(f'    <geom name="{part.name}" type="mesh" mesh="{part.name}" material="{part.name}" '
                     f'contype="0" conaffinity="0" group="1"/>')
    # each visual geom's instance and class, for the MJCF's readers (segmentation)
    texts = [f'    <text name="gridnav_instance:{p.name}" data="{p.instance}"/>' for p in parts]
    texts += [f'    <text name="gridnav_class:{p.name}" data="{_attribute(p.label)}"/>' for p in parts if p.label]
    vertices = np.concatenate([p.vertices for p in parts])
    lo = vertices[:, :2].min(axis=0) - config.resolution
    hi = vertices[:, :2].max(axis=0) + config.resolution
    shape = tuple(np.ceil((hi - lo) / config.resolution).astype(int))
    bands, floor = occupancy(parts, lo, shape, config.resolution)
    if not floor.any():
        raise GridnavError(f"{config.input}: no floor found (no upward-facing surface near the lowest level); "
                           f"check --up")
    r = config.resolution
    boxes = 0
    for b, (bottom, top) in enumerate(BANDS):
        blocked = bands[b] | ~floor
        for i0, j0, i1, j1 in rectangles(blocked):
            centre = lo + (np.array([i0 + i1 + 1, j0 + j1 + 1]) / 2) * r
            half = np.array([i1 - i0 + 1, j1 - j0 + 1]) * r / 2
            geoms.append(f'    <geom name="collision_{boxes}" type="box" pos="{centre[0]:.4f} {centre[1]:.4f} '
                         f'{(bottom + top) / 2:.4f}" size="{half[0]:.4f} {half[1]:.4f} {(top - bottom) / 2:.4f}" '
                         f'rgba="0 0 0 0" group="3"/>')
            boxes += 1
    floor_lo = lo + np.argwhere(floor).min(axis=0) * r
    floor_hi = lo + (np.argwhere(floor).max(axis=0) + 1) * r
    centre, half = (floor_lo + floor_hi) / 2, (floor_hi - floor_lo) / 2
    xml = f"""<!-- Made by gridnav import-mesh from {provenance_path(config.input)}: run it again rather than edit. -->
<mujoco model="{scene_name}">
  <compiler meshdir="meshes" texturedir="textures"/>
  <visual>
    <global offwidth="256" offheight="256"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
  </visual>
  <custom>
    <numeric name="gridnav_grid_step" data="{config.grid_step:g}"/>
{chr(10).join(texts)}
  </custom>
  <asset>
    <texture name="gridnav_sky" type="skybox" builtin="gradient" rgb1="0.75 0.8 0.85" rgb2="0.95 0.95 0.95"
             width="64" height="64"/>
{chr(10).join(assets)}
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 5" dir="0 0 -1" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
    <geom name="floor" type="plane" pos="{centre[0]:.4f} {centre[1]:.4f} 0" size="{half[0]:.4f} {half[1]:.4f} 0.1"
          rgba="0 0 0 0" group="3"/>
{chr(10).join(geoms)}
  </worldbody>
</mujoco>
"""
    (folder / f"{scene_name}.xml").write_text(xml)
    return {"scene": f"{scene_name}.xml", "parts": len(parts), "collision_boxes": boxes,
            **areas(parts, bands, floor, r), "floor_z_in_input": float(floor_z),
            "labels": sorted({p.label for p in parts if p.label}),
            "geoms": [{"geom": p.name, "instance": p.instance, "class": p.label, "triangles": len(p.faces),
                       "texture": p.image is not None} for p in parts],
            "bands_m": [list(b) for b in BANDS], "resolution_m": r}


def _write_obj(path: Path, part: Part):
    """The part as an OBJ of one shape: positions, texture coordinates where it has them, faces.
    MuJoCo takes a mesh of four vertices or more: a smaller one gets unused copies of its first."""
    vertices, uv = part.vertices, part.uv
    if len(vertices) < 4:
        vertices = np.concatenate([vertices, np.repeat(vertices[:1], 4 - len(vertices), axis=0)])
        uv = None if uv is None else np.concatenate([uv, np.repeat(uv[:1], 4 - len(uv), axis=0)])
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    if uv is not None:
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in uv]
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in part.faces + 1]
    else:
        lines += [f"f {a} {b} {c}" for a, b, c in part.faces + 1]
    path.write_text("\n".join(lines) + "\n")


def _attribute(text: str) -> str:
    """``text`` as an XML attribute value (quotes and markup escaped)."""
    from xml.sax.saxutils import quoteattr

    return quoteattr(str(text))[1:-1]


def _slug(text: str) -> str:
    slug = re.sub(r"[^A-Za-z0-9_]+", "_", str(text)).strip("_")
    return slug or "part"


def _unique(names: list[str]) -> list[str]:
    seen, out = {}, []
    for name in names:
        count = seen.get(name, 0)
        seen[name] = count + 1
        out.append(name if count == 0 else f"{name}_{count}")
    return out

