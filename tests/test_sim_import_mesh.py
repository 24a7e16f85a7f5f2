"""gridnav import-mesh: meshes and composed scenes into MuJoCo scene folders, on the public test
meshes in ../shared/fixtures/meshes and on meshes made here with trimesh."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import MESH_FIXTURES

from gridnav.cli import main
from gridnav.errors import GridnavError

trimesh = pytest.importorskip("trimesh")
if importlib.util.find_spec("mujoco") is None:  # not imported here: mujoco fixes its GL backend at import
    pytest.skip("needs MuJoCo (the [render] extra)", allow_module_level=True)
from PIL import Image  # noqa: E402  (with trimesh: the [render] extra)

from gridnav.sim.import_mesh import (  # noqa: E402
    ImportMeshConfig,
    floor_height,
    import_mesh,
    rectangles,
    surface_points,
)

fixtures = pytest.mark.skipif(not MESH_FIXTURES.is_dir(), reason=f"no mesh fixtures at {MESH_FIXTURES}")


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def imported(tmp_path, source, **options):
    out = tmp_path / "scene"
    result = import_mesh(ImportMeshConfig(input=str(source), output=str(out), **options), echo=lambda line: None)
    return out, result


def grid_of(out, result, step=0.5):
    from gridnav.sim.scene import scene_grid

    return scene_grid(out / result["scene"], grid_step=step)


def room_shell(path, size=(4.0, 3.0, 2.5)):
    """A closed box room seen from inside (one mesh, normals inward), with a crate in a corner."""
    shell = trimesh.creation.box(extents=size)
    shell.invert()
    shell.apply_translation([size[0] / 2, size[1] / 2, size[2] / 2])
    crate = trimesh.creation.box(extents=(0.8, 0.8, 0.6))
    crate.apply_translation([0.5, 0.5, 0.3])
    trimesh.Scene({"shell": shell, "crate": crate}).export(path)  # glTF: stored Y-up by its specification
    return path


def test_a_room_shell_is_free_inside_and_its_walls_and_furniture_block(tmp_path):
    out, result = imported(tmp_path, room_shell(tmp_path / "room.glb", size=(4.0, 3.0, 2.5)), up="z")
    assert (out / "room.xml").is_file() and (out / "import.json").is_file() and not list(tmp_path.glob(".*partial*"))
    assert abs(result["floor_m2"] - 12.0) < 0.7  # the floor's own area (4 x 3 m), to the raster
    # against the mesh's own: its floor triangles' 12 m², less the crate's 0.64 m² and the raster cell the walls
    # take along the 14 m of them (the raster's cost: 0.7 m²); where the robot's centre can stand, 0.18 m from the
    # walls and the crate (0.1 m from two walls: its 0.18 m margin merges with theirs), exactly 3.64 x 2.64 m less
    # a 0.9 m square with one rounded corner, 8.81 m²; the raster's lost cell along the walls makes it a little less
    assert abs(result["floor_mesh_m2"] - 12.0) < 1e-6 and abs(result["free_m2"] - (12.0 - 0.64 - 14 * 0.05)) < 0.15
    exact = 3.64 * 2.64 - 0.9 ** 2 + 0.18 ** 2 * (1 - np.pi / 4)
    assert exact - 0.25 < result["standable_m2"] < exact + 0.05
    grid = grid_of(out, result)
    # 8 x 6 cells of 0.5 m, centred 0.25 m from the walls: free but for the crate's four (a hull would block all)
    assert grid.free.shape == (8, 6) and grid.free.sum() == 48 - 4 and not grid.free[:2, :2].any()
    from gridnav.sim.scene import scene_grid

    wide = scene_grid(out / result["scene"], grid_step=0.5, robot_radius=0.3)  # 0.3 m from the centres: the walls
    assert not wide.free[0, :].any() and not wide.free[:, 0].any() and wide.free[3:6, 2:4].all()


def test_a_room_shell_with_inverted_normals_is_turned_with_a_warning(tmp_path):
    room_shell(tmp_path / "in.glb")
    scene = trimesh.load(tmp_path / "in.glb", force="scene", process=False)
    scene.geometry["shell"].invert()  # the shell's normals back outward, as a careless export leaves them
    scene.export(tmp_path / "out.glb")
    lines = []
    out = tmp_path / "scene"
    result = import_mesh(ImportMeshConfig(input=str(tmp_path / "out.glb"), output=str(out), up="z"), echo=lines.append)
    assert result["warnings"] == ["out_shell: its normals point out of the room (the floor faces down): its faces "
                                  "were turned"] and sum("warning" in line for line in lines) == 1
    assert result["floor_z_in_input"] == 0.0  # not the ceiling, which faced up
    for folder in ("inward", "slab"):
        (tmp_path / folder).mkdir()
    inward, expected = imported(tmp_path / "inward", tmp_path / "in.glb", up="z")
    assert grid_of(out, result).free.sum() == grid_of(inward, expected).free.sum() == 44
    trimesh.creation.box(extents=(3.0, 3.0, 0.1)).export(tmp_path / "slab.glb")  # its underside: no inverted floor
    _, slab = imported(tmp_path / "slab", tmp_path / "slab.glb", up="z")
    assert slab["warnings"] == [] and abs(slab["floor_z_in_input"] - 0.05) < 0.01


def test_the_up_axis_the_floor_and_the_scale(tmp_path):
    source = room_shell(tmp_path / "room.glb", size=(4.0, 3.0, 2.5))
    _out, result = imported(tmp_path, source, up="z", scale=2.0)
    assert abs(result["floor_m2"] - 48.0) < 2.0  # scaled by 2: 8 x 6 m
    shifted = trimesh.creation.box(extents=(3, 3, 0.1))
    shifted.apply_translation([0, 0, 5.0])  # a floor slab 5 m up: the floor goes to z = 0
    parts = [type("P", (), {"vertices": shifted.vertices, "faces": shifted.faces})]
    assert abs(floor_height(parts) - 5.05) < 0.02


def test_rectangles_cover_exactly_the_marked_cells():
    rng = np.random.default_rng(0)
    mask = rng.random((17, 11)) < 0.4
    covered = np.zeros_like(mask, dtype=int)
    for i0, j0, i1, j1 in rectangles(mask):
        covered[i0:i1 + 1, j0:j1 + 1] += 1
    np.testing.assert_array_equal(covered, mask.astype(int))  # every cell once, nothing else
    assert rectangles(np.ones((5, 4), bool)) == [(0, 0, 4, 3)]


def test_surface_points_are_no_further_apart_than_asked():
    triangle = np.array([[[0, 0, 0], [2.0, 0, 0], [0, 1.0, 0]]])
    points = surface_points(triangle, 0.1)
    assert points[:, 0].max() == pytest.approx(2.0) and points[:, 1].max() == pytest.approx(1.0)
    grid = np.array(np.meshgrid(np.linspace(0.01, 1.3, 20), np.linspace(0.01, 0.3, 5))).reshape(2, -1).T
    inside = grid[grid[:, 0] / 2 + grid[:, 1] < 1]
    nearest = np.min(np.linalg.norm(points[None, :, :2] - inside[:, None], axis=2), axis=1)
    assert nearest.max() < 0.1


def _quad_glb(path, image):
    """A 1 x 1 m textured quad standing on the floor (v = 1 at its top), a floor under it."""
    quad = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], faces=[[0, 1, 2], [0, 2, 3]],
                           visual=trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]], image=image),
                           process=False)
    floor = trimesh.creation.box(extents=(4, 4, 0.02))
    floor.apply_translation([0.5, 1.0, -0.01])
    trimesh.Scene({"quad": quad, "floor": floor}).export(path)
    return path


def test_textures_are_kept_upright_and_in_their_colours(tmp_path):
    pixels = np.zeros((64, 64, 3), np.uint8)
    pixels[:32] = (230, 20, 20)   # the image's top half red
    pixels[32:] = (20, 20, 230)   # its bottom half blue
    out, result = imported(tmp_path, _quad_glb(tmp_path / "quad.glb", Image.fromarray(pixels)), up="z")
    assert len(list((out / "textures").glob("*.png"))) == 1
    code = ("import sys, numpy as np; from gridnav.sim.render import ViewRenderer, select_gl; select_gl('auto')\n"
            "from gridnav.sim.scene import load_model\n"
            "with ViewRenderer(load_model(sys.argv[1]), 64, 64, 40) as r:\n"
            "    np.save(sys.argv[2], r.render(0.5, -1.5, np.pi / 2, 0.5))")  # facing the quad, from 1.5 m
    subprocess.run([sys.executable, "-c", code, str(out / result["scene"]), str(tmp_path / "view.npy")], check=True,
                   capture_output=True)
    view = np.load(tmp_path / "view.npy").astype(int)
    top, bottom = view[20, 32], view[44, 32]
    assert top[0] > top[2] + 40 and bottom[2] > bottom[0] + 40, (top, bottom)


def test_a_scans_vertex_colours_are_baked_into_a_texture(tmp_path):
    scan = trimesh.creation.box(extents=(3, 3, 0.1))
    scan.apply_translation([0, 0, -0.05])
    scan.visual.vertex_colors = np.tile([200, 120, 40, 255], (len(scan.vertices), 1))
    scan.export(tmp_path / "scan.ply")
    out, _result = imported(tmp_path, tmp_path / "scan.ply")
    (texture,) = (out / "textures").glob("*.png")
    assert tuple(np.asarray(Image.open(texture))[0, 0][:3]) == (200, 120, 40)
    assert "vt " in next((out / "meshes").glob("*.obj")).read_text()


def test_a_missing_texture_is_one_warning_and_the_base_colour(tmp_path):
    (tmp_path / "room.mtl").write_text("newmtl wall\nKd 0.8 0.2 0.2\nmap_Kd missing texture.png\n")
    (tmp_path / "room.obj").write_text("mtllib room.mtl\nusemtl wall\nv -2 -2 0\nv 2 -2 0\nv 2 2 0\nv -2 2 0\n"
                                       "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    lines = []
    result = import_mesh(ImportMeshConfig(input=str(tmp_path / "room.obj"), output=str(tmp_path / "s"), up="z"),
                         echo=lines.append)
    assert (tmp_path / "s" / "room.xml").is_file() and not list((tmp_path / "s" / "textures").iterdir())
    assert 'rgba="0.8 0.2 0.2 1"' in (tmp_path / "s" / "room.xml").read_text()
    assert result["warnings"] == ["room.obj: names 'missing texture.png', which is missing; the base colour is used "
                                  "instead"]
    assert lines[0] == "  warning: " + result["warnings"][0] and len(lines) == 2  # the warning, the summary
    # a .gltf naming an image file that is not beside it: the same
    quad = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], faces=[[0, 1, 2], [0, 2, 3]],
                           visual=trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]],
                                                                image=Image.new("RGB", (8, 8), (200, 50, 50))),
                           process=False)
    files = quad.export(file_type="gltf")
    (tmp_path / "g").mkdir()
    for name, data in files.items():
        (tmp_path / "g" / name).write_bytes(data)
    gltf = json.loads(files["model.gltf"])
    gltf["images"] = [{"uri": "gone.png"}]
    (tmp_path / "g" / "model.gltf").write_text(json.dumps(gltf))
    result = import_mesh(ImportMeshConfig(input=str(tmp_path / "g" / "model.gltf"), output=str(tmp_path / "gs"),
                                          up="z"), echo=lambda line: None)
    assert result["warnings"] == ["model.gltf: names 'gone.png', which is missing; the base colour is used instead"]


@fixtures
@pytest.mark.slow
def test_the_habitat_room_glb_imports_renders_and_keeps_its_furniture_out_of_the_free_area(tmp_path):
    out, result = imported(tmp_path, MESH_FIXTURES / "habitat-sim" / "simple_room.glb")
    grid = grid_of(out, result)
    floor_cells = result["floor_m2"] / 0.25
    assert 0.5 * floor_cells < grid.free.sum() < 0.98 * floor_cells  # the table and the box take their place
    h5 = tmp_path / "room.h5"
    rendered = run("render-scene", out / result["scene"], "-o", h5, "--size", "16x16", "--samples", "1",
                   "--grid-step", "1.0", "--workers", "1")
    assert rendered.exit_code == 0, rendered.output
    assert run("validate", h5).exit_code == 0


@fixtures
@pytest.mark.slow
def test_a_composed_scene_file_places_textured_objects_with_their_classes(tmp_path):
    meshes = MESH_FIXTURES
    scene = tmp_path / "scene.toml"
    scene.write_text(f"""
[stage]
mesh = "{meshes / 'habitat-sim' / 'simple_room.glb'}"
up = "z"

[[objects]]
mesh = "{meshes / 'habitat-sim' / 'chair.glb'}"
translation = [-3.0, 3.0, 0.15]
yaw_deg = 90
class = "chair"

[[objects]]
mesh = "{meshes / 'trimesh' / 'fuze.obj'}"
translation = [-1.5, 3.0, 0.15]
scale = 4.0
up = "z"
class = "bottle"
""")
    out, result = imported(tmp_path, scene)
    assert result["labels"] == ["bottle", "chair", "cube"] and result["parts"] == 9  # the stage's nodes: Cube...
    assert len(list((out / "textures").glob("*.png"))) == 2  # the chair's embedded JPEG, fuze's "fuze uv.jpg"
    record = json.loads((out / "import.json").read_text())
    assert {Path(name).name for name in record["inputs"]} == {"simple_room.glb", "chair.glb", "fuze.obj"}
    chairs = [g["geom"] for g in record["geoms"] if g["class"] == "chair"]
    assert len(chairs) == 1 and record["geoms"][0]["class"] == "cube"  # the stage's: from its node's name
    stage = [g["instance"] for g in record["geoms"] if g["class"] == "cube"]
    assert len(set(stage)) == 7  # a stage's nodes are instances of their own, an object one instance
    import mujoco  # after the import above has chosen the GL backend

    model = mujoco.MjModel.from_xml_path(str(out / result["scene"]))
    label = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXT, f"gridnav_class:{chairs[0]}")
    start, size = model.text_adr[label], model.text_size[label]
    assert bytes(model.text_data[start:start + size - 1]).decode() == "chair"  # carried into the MJCF


@fixtures
@pytest.mark.slow
def test_a_habitat_scene_instance_takes_the_dataset_configs_overrides(tmp_path):
    instance = MESH_FIXTURES / "habitat-sim" / "dataset_0" / "scenes" / "dataset_test_scene.scene_instance.json"
    _out, result = imported(tmp_path, instance)
    assert result["labels"] == ["dataset_test_object1", "dataset_test_object2", "floor"]  # the stage: its node
    # the stage config scales by 2 but the dataset's template modified_test_stage by 1: a 20 x 20 m floor
    assert 200 < result["floor_m2"] <= 405


@pytest.mark.parametrize("case, message", [
    ("draco", "KHR_draco_mesh_compression (Draco mesh compression), which gridnav does not decode"),
    ("too_many", "more than the limit of 10 (simplify the mesh, or raise the limit with --max-triangles)"),
    ("nan", "not finite"),
    ("no_faces", "holds no triangles"),
    ("unknown_key", "unknown key 'colour'"),
    ("missing_asset", "which is not a file beside it"),
    ("inside_input", "holds the input"),
    ("huge_texture", "its texture big.png is 20,000 x 20,000 pixels, more than gridnav decodes"),
    ("huge_glb_texture", "its texture image 0 is 20,000 x 20,000 pixels"),
])
def test_bad_input_is_one_error_line_and_nothing_written(tmp_path, case, message):
    source, out = tmp_path / "in" / "x.obj", tmp_path / "out"
    source.parent.mkdir()
    source.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    if case == "draco":
        source = source.with_suffix(".gltf")
        source.write_text(json.dumps({"asset": {"version": "2.0"}, "extensionsRequired":
                                      ["KHR_draco_mesh_compression"]}))
    elif case == "too_many":
        source.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "f 1 2 3\n" * 11)
    elif case == "nan":
        source.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    elif case == "no_faces":
        source.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    elif case in ("unknown_key", "missing_asset"):
        source = source.with_suffix(".toml")
        source.write_text('[stage]\nmesh = "x.obj"\ncolour = "red"\n' if case == "unknown_key"
                          else '[stage]\nmesh = "nowhere.glb"\n')
        (source.parent / "x.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    elif case == "inside_input":
        out = source.parent
    elif case == "huge_texture":  # a PNG header declaring 20000 x 20000: refused before anything is decoded
        (source.parent / "big.png").write_bytes(_png_header(20000, 20000))
        (source.parent / "x.mtl").write_text("newmtl a\nmap_Kd big.png\n")
        source.write_text("mtllib x.mtl\nusemtl a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n")
    elif case == "huge_glb_texture":
        source = _quad_glb(source.with_suffix(".glb"), Image.new("RGB", (4, 4)))
        data = source.read_bytes()
        header = data.index(b"\x89PNG") + 8  # the embedded PNG's IHDR chunk (25 bytes) after its signature
        source.write_bytes(data[:header] + _png_header(20000, 20000)[8:33] + data[header + 25:])
    args = ["import-mesh", source, "-o", out] + (["--max-triangles", "10"] if case == "too_many" else [])
    result = run(*args)
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.startswith("Error:")]
    assert len(lines) == 1 and message in lines[0], result.output
    assert "Traceback" not in result.output and not (tmp_path / "out").exists()
    assert not [p for p in tmp_path.rglob("*") if "partial" in p.name]


def _png_header(width, height):
    """The bytes of a PNG declaring ``width`` x ``height`` with one row of pixel data."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    rows = zlib.compress(b"\x00" + b"\x80" * (3 * width))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", rows) + chunk(b"IEND", b""))


def test_import_mesh_help():
    result = run("import-mesh", "--help")
    assert result.exit_code == 0 and "--max-triangles" in result.output


def test_an_existing_scene_folder_is_never_replaced(tmp_path):
    source = room_shell(tmp_path / "room.glb")
    (tmp_path / "scene").mkdir()
    (tmp_path / "scene" / "keep.txt").write_text("mine")
    with pytest.raises(GridnavError, match="exists and is not an empty folder"):
        imported(tmp_path, source)
    assert (tmp_path / "scene" / "keep.txt").read_text() == "mine"


def test_a_gltf_with_external_buffers_and_an_obj_with_transparent_materials(tmp_path):
    quad = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1]], faces=[[0, 1, 2], [0, 2, 3]],
                           visual=trimesh.visual.TextureVisuals(uv=[[0, 0], [1, 0], [1, 1], [0, 1]],
                                                                image=Image.new("RGB", (8, 8), (200, 50, 50))),
                           process=False)
    floor = trimesh.creation.box(extents=(3, 3, 0.02))
    files = trimesh.Scene({"quad": quad, "floor": floor}).export(file_type="gltf")
    (tmp_path / "gltf").mkdir()
    for name, data in files.items():
        (tmp_path / "gltf" / name).write_bytes(data)
    assert any(name.endswith(".bin") for name in files)  # the buffers are files of their own
    out, result = imported(tmp_path, tmp_path / "gltf" / "model.gltf", up="z")
    assert result["parts"] == 2 and len(list((out / "textures").glob("*.png"))) == 1
    (tmp_path / "t.mtl").write_text("newmtl glass\nKd 0.2 0.6 0.9\nd 0.4\nnewmtl wall\nKd 0.9 0.9 0.8\nTr 0.25\n")
    (tmp_path / "t.obj").write_text("mtllib t.mtl\nusemtl glass\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n"
                                    "usemtl wall\nv 0 0 1\nv 1 0 1\nv 1 1 1\nf 4 5 6\n")
    mesh_out = tmp_path / "obj"
    import_mesh(ImportMeshConfig(input=str(tmp_path / "t.obj"), output=str(mesh_out), up="z"),
                echo=lambda line: None)
    xml = (mesh_out / "t.xml").read_text()  # one triangle a part: padded to MuJoCo's four vertices, and compiled
    assert 'rgba="0.2 0.6 0.902 0.4"' in xml and 'rgba="0.902 0.902 0.8 0.75"' in xml
    # "Tr 1" alone would hide the material: MeshLab writes it for opaque ones (fuze.obj.mtl does)
    (tmp_path / "t.mtl").write_text("newmtl a\nKd 1 1 1\nTr 1.000000\nnewmtl b\nKd 1 1 1\nd 0.5\nTr 0\n")
    (tmp_path / "t.obj").write_text("mtllib t.mtl\nusemtl a\nv 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 3\n"
                                    "usemtl b\nv 0 0 1\nv 1 0 1\nv 1 1 1\nf 4 5 6\n")
    import_mesh(ImportMeshConfig(input=str(tmp_path / "t.obj"), output=str(tmp_path / "obj2"), up="z"),
                echo=lambda line: None)
    xml = (tmp_path / "obj2" / "t.xml").read_text()
    assert 'rgba="1 1 1 1"' in xml and 'rgba="1 1 1 0.5"' in xml  # d wins over Tr


def test_a_killed_imports_half_made_folder_is_removed_by_the_next(tmp_path):
    stale = tmp_path / ".scene.partial-999999"  # a process that no longer runs
    (stale / "meshes").mkdir(parents=True)
    (stale / "meshes" / "a.obj").write_text("v 0 0 0\n")
    imported(tmp_path, room_shell(tmp_path / "room.glb"), up="z")
    assert not stale.exists() and (tmp_path / "scene" / "room.xml").is_file()


def test_the_output_folders_parents_are_made_and_a_refusal_makes_none(tmp_path):
    source = room_shell(tmp_path / "room.glb")
    refused = run("import-mesh", source, "-o", tmp_path / "new" / "scene", "--max-triangles", "1")
    assert refused.exit_code == 1 and not (tmp_path / "new").exists()
    made = run("import-mesh", source, "-o", tmp_path / "new" / "scene", "--up", "z")
    assert made.exit_code == 0, made.output
    assert (tmp_path / "new" / "scene" / "room.xml").is_file()


def _crate_scene(tmp_path, classes=None):
    """A 3 x 3 m floor slab (the stage) and a 0.5 m crate on it at x 2.0..2.5, y 1.0..1.5."""
    floor = trimesh.creation.box(extents=(3.0, 3.0, 0.04))
    floor.apply_translation([1.5, 1.5, -0.02])
    trimesh.Scene({"slab": floor}).export(tmp_path / "floor.glb")
    trimesh.creation.box(extents=(0.5, 0.5, 0.5)).export(tmp_path / "crate.glb")
    (tmp_path / "room.toml").write_text('[stage]\nmesh = "floor.glb"\nup = "z"\n\n[[objects]]\nmesh = "crate.glb"\n'
                                        'up = "z"\ntranslation = [2.25, 1.25, 0.25]\nclass = "crate"\n')
    options = {"classes": str(classes)} if classes else {}
    return imported(tmp_path, tmp_path / "room.toml", **options)


@pytest.mark.slow
def test_segmentation_and_depth_of_an_imported_scene_are_right(tmp_path):
    (tmp_path / "classes.toml").write_text('[classes]\n"slab*" = "floor"\n')
    out, result = _crate_scene(tmp_path, classes=tmp_path / "classes.toml")
    h5 = tmp_path / "room.h5"
    rendered = run("render-scene", out / result["scene"], "-o", h5, "--size", "24x24", "--samples", "1",
                   "--noise", "none", "--segmentation", "--depth", "--workers", "1")
    assert rendered.exit_code == 0, rendered.output
    assert run("validate", h5).exit_code == 0
    from gridnav.data.dataset import load_grid

    grid = load_grid(h5)
    names = grid.labels.class_name
    assert names[0] == "background" and set(names) == {"background", "floor", "crate"}
    assert np.array_equal(np.isinf(grid.depth), grid.instance == 0)  # depth is inf exactly where no geometry is
    assert (grid.classes[:, 0, 0] == 0).mean() > 0.8  # the top row: mostly sky (the crate where it is near)
    x, y, _yaw = grid.view_pose[:, 0].T
    facing = np.flatnonzero((grid.rotation == 0) & (np.abs(y - 1.25) < 0.1) & (x < 1.6))
    assert len(facing) >= 2
    centre = grid.depth[facing, 0, 12, 12]  # planar depth at the image centre = the distance to the crate's face
    assert np.allclose(centre, 2.0 - x[facing], atol=0.03), (centre, 2.0 - x[facing])
    assert (np.asarray(names)[grid.classes[facing, 0, 12, 12]] == "crate").all()
    assert (np.asarray(names)[grid.classes[facing, 0, -1]] == "floor").all()  # the bottom row: the floor
    crate = grid.labels.instance_name.index("object_1_crate")
    assert (grid.instance[facing, 0, 12, 12] == crate).all()


def test_a_class_mapping_file_wins_and_a_bad_one_is_one_error_line(tmp_path):
    (tmp_path / "classes.toml").write_text('[classes]\n"*crate*" = "box"\n"slab" = "floor"\n')
    _out, result = _crate_scene(tmp_path, classes=tmp_path / "classes.toml")
    assert result["labels"] == ["box", "floor"]
    bad = tmp_path / "bad.toml"
    for text, message in (('[other]\n"a" = "b"\n', "unknown key 'other'"),
                          ('[classes]\n"a" = 3\n', "must name a class"),
                          ("[classes\n", "not a readable TOML class mapping")):
        bad.write_text(text)
        refused = run("import-mesh", tmp_path / "room.toml", "-o", tmp_path / "again", "--classes", bad)
        assert refused.exit_code == 1 and message in refused.output and "Traceback" not in refused.output
        assert not (tmp_path / "again").exists()


def test_the_label_rules_on_a_bundled_scene():
    from gridnav.sim.bundled import SCENES
    from gridnav.sim.labels import scene_labels
    from gridnav.sim.scene import load_model

    model = load_model(SCENES / "kitchen.xml")
    labels, lookup = scene_labels(model)
    assert labels.instance_name[0] == labels.class_name[0] == "background" and labels.problems() == []
    assert labels.class_of("chair_2") == "chair" and labels.class_of("wall_0") == "wall"
    assert labels.class_of("dining_leg3") == "dining_leg" and labels.class_of("floor") == "floor"
    assert "ceiling" in labels.instance_name and lookup[0] == 0 and lookup.max() == len(labels.instance_name) - 1


def test_data_and_preview_take_an_imported_scene_like_a_bundled_one(tmp_path):
    out, result = _crate_scene(tmp_path)
    rendered = run("data", "--scenes", out / result["scene"], "-o", tmp_path / "data", "--size", "16",
                   "--samples", "1", "--workers", "1")
    assert rendered.exit_code == 0, rendered.output
    h5 = tmp_path / "data" / "room.h5"
    assert run("validate", h5).exit_code == 0
    again = run("data", "--scenes", out / result["scene"], "-o", tmp_path / "data", "--size", "16", "--samples", "1",
                "--workers", "1")
    assert "up to date" in again.output
    assert run("preview", h5, "-o", tmp_path / "p.png").exit_code == 0 and (tmp_path / "p.png").stat().st_size
    missing = run("data", "--scenes", tmp_path / "nowhere.xml", "-o", tmp_path / "data")
    assert missing.exit_code == 1 and "no such scene file" in missing.output
