"""Generate gridnav's bundled indoor scenes: MJCF files, procedural textures and trimesh meshes.

    python tools/make_scenes.py [--out scenes]

Writes ``scenes/NAME.xml`` for six themed rooms, ``scenes/textures/*.png`` (procedural,
seeded) and ``scenes/meshes/*.obj`` (built with trimesh from primitives). The outputs are
committed; run this again after changing it, then ``python tools/scene_table.py`` to
refresh ``scenes/README.md``. Every room's floor spans [0, W] x [0, D] with walls outside
it, so cells of the default step tile the floor exactly.
"""

import argparse
from pathlib import Path

import cv2
import numpy as np
import trimesh

from gridnav.sim.textures import TEXTURES

WALL_HEIGHT = 2.5
WALL_THICKNESS = 0.1


# ---------------------------------------------------------------- textures (gridnav.sim.textures)

def write_textures(folder: Path, seed: int = 0):
    folder.mkdir(parents=True, exist_ok=True)
    for k, (name, make) in enumerate(TEXTURES.items()):
        image = (make(np.random.default_rng([seed, k])) * 255).round().astype(np.uint8)
        cv2.imwrite(str(folder / f"{name}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))


# ---------------------------------------------------------------- meshes

def _box(extents, centre):
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def _cylinder(radius, height, centre, sections=24):
    return trimesh.creation.cylinder(radius=radius, height=height, sections=sections,
                                     transform=trimesh.transformations.translation_matrix(centre))


def mesh_toilet():
    bowl = trimesh.creation.cone(radius=0.2, height=0.42, sections=24)
    bowl.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    bowl.apply_translation([0.05, 0, 0.42])
    seat = _cylinder(0.21, 0.04, [0.05, 0, 0.42])
    tank = _box([0.18, 0.4, 0.35], [-0.16, 0, 0.6])
    base = _cylinder(0.12, 0.2, [0.05, 0, 0.1])
    return trimesh.util.concatenate([bowl, seat, tank, base])


def mesh_bathtub(length=1.6, width=0.75, height=0.55, wall=0.07):
    parts = [_box([length, width, wall], [0, 0, wall / 2])]
    parts += [_box([length, wall, height], [0, s * (width - wall) / 2, height / 2]) for s in (-1, 1)]
    parts += [_box([wall, width, height], [s * (length - wall) / 2, 0, height / 2]) for s in (-1, 1)]
    return trimesh.util.concatenate(parts)


def mesh_sink():
    pedestal = _cylinder(0.08, 0.75, [0, 0, 0.375])
    basin = trimesh.creation.cone(radius=0.28, height=0.18, sections=24)
    basin.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    basin.apply_translation([0, 0, 0.9])
    return trimesh.util.concatenate([pedestal, basin])


def mesh_plant():
    pot = _cylinder(0.16, 0.35, [0, 0, 0.175], sections=20)
    leaves = []
    rng = np.random.default_rng(4)
    for _ in range(7):
        ball = trimesh.creation.icosphere(subdivisions=1, radius=rng.uniform(0.14, 0.22))
        ball.apply_translation([rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12), rng.uniform(0.5, 0.85)])
        leaves.append(ball)
    return trimesh.util.concatenate([pot] + leaves)


def mesh_armchair():
    seat = _box([0.7, 0.7, 0.4], [0, 0, 0.2])
    back = _box([0.18, 0.7, 0.5], [-0.26, 0, 0.65])
    arms = [_box([0.7, 0.14, 0.25], [0, s * 0.28, 0.52]) for s in (-1, 1)]
    return trimesh.util.concatenate([seat, back] + arms)


def mesh_chair():
    seat = _box([0.42, 0.42, 0.05], [0, 0, 0.45])
    back = _box([0.04, 0.42, 0.45], [-0.19, 0, 0.7])
    legs = [_box([0.04, 0.04, 0.45], [sx * 0.18, sy * 0.18, 0.225]) for sx in (-1, 1) for sy in (-1, 1)]
    return trimesh.util.concatenate([seat, back] + legs)


def mesh_lamp():
    base = _cylinder(0.15, 0.04, [0, 0, 0.02])
    pole = _cylinder(0.02, 1.5, [0, 0, 0.77])
    shade = trimesh.creation.cone(radius=0.25, height=0.3, sections=24)
    shade.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    shade.apply_translation([0, 0, 1.75])
    return trimesh.util.concatenate([base, pole, shade])


def mesh_round_table(radius=0.45, height=0.75):
    top = _cylinder(radius, 0.04, [0, 0, height - 0.02], sections=32)
    column = _cylinder(0.05, height - 0.04, [0, 0, (height - 0.04) / 2])
    foot = _cylinder(0.28, 0.04, [0, 0, 0.02], sections=32)
    return trimesh.util.concatenate([top, column, foot])


def mesh_water_cooler():
    body = _box([0.32, 0.32, 1.0], [0, 0, 0.5])
    bottle = _cylinder(0.13, 0.4, [0, 0, 1.2], sections=24)
    return trimesh.util.concatenate([body, bottle])


MESHES = {"toilet": mesh_toilet, "bathtub": mesh_bathtub, "sink": mesh_sink, "plant": mesh_plant,
          "armchair": mesh_armchair, "chair": mesh_chair, "lamp": mesh_lamp, "round_table": mesh_round_table,
          "water_cooler": mesh_water_cooler}


def write_meshes(folder: Path):
    folder.mkdir(parents=True, exist_ok=True)
    for name, make in MESHES.items():
        mesh = make()
        mesh.merge_vertices()
        mesh.export(folder / f"{name}.obj")


# ---------------------------------------------------------------- rooms

class Room:
    """An MJCF room: floor [0, W] x [0, D], walls outside it, furniture inside."""

    def __init__(self, name, width, depth, *, step, floor, wall, floor_repeat=None, ceiling="plaster"):
        self.name, self.width, self.depth, self.step = name, width, depth, step
        self.materials = {}
        self.meshes = set()
        self.geoms = []
        self.material("floor", floor, repeat=floor_repeat or (width, depth))
        self.material("wall", wall, repeat=(2, 1))
        self.material("ceiling", ceiling, repeat=(width, depth))
        t, h = WALL_THICKNESS, WALL_HEIGHT
        for n, (x, y, sx, sy) in enumerate((
                (-t / 2, depth / 2, t / 2, depth / 2 + t), (width + t / 2, depth / 2, t / 2, depth / 2 + t),
                (width / 2, -t / 2, width / 2 + t, t / 2), (width / 2, depth + t / 2, width / 2 + t, t / 2))):
            self.geoms.append(f'<geom name="wall_{n}" type="box" pos="{x:g} {y:g} {h / 2:g}" '
                              f'size="{sx:g} {sy:g} {h / 2:g}" material="wall"/>')

    def material(self, name, texture, repeat=(1, 1), rgba=None, specular=0.1):
        """A material on a texture file, or a plain colour when ``texture`` is None."""
        self.materials[name] = (texture, repeat, rgba, specular)
        return name

    def box(self, name, x, y, sx, sy, h, material, z=0.0, yaw=0.0):
        """A box of footprint 2·sx by 2·sy, from z to z + h."""
        self.geoms.append(f'<geom name="{name}" type="box" pos="{x:g} {y:g} {z + h / 2:g}" '
                          f'size="{sx:g} {sy:g} {h / 2:g}" euler="0 0 {yaw:g}" material="{material}"/>')

    def cylinder(self, name, x, y, r, h, material, z=0.0):
        self.geoms.append(f'<geom name="{name}" type="cylinder" pos="{x:g} {y:g} {z + h / 2:g}" '
                          f'size="{r:g} {h / 2:g}" material="{material}"/>')

    def mesh(self, name, mesh, x, y, material, yaw=0.0):
        self.meshes.add(mesh)
        self.geoms.append(f'<geom name="{name}" type="mesh" mesh="{mesh}" pos="{x:g} {y:g} 0" '
                          f'euler="0 0 {yaw:g}" material="{material}"/>')

    def table(self, name, x, y, sx, sy, material, h=0.75):
        """A table with a top and four legs (the robot fits between the legs of large ones)."""
        self.box(f"{name}_top", x, y, sx, sy, 0.04, material, z=h - 0.04)
        for k, (dx, dy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
            self.box(f"{name}_leg{k}", x + dx * (sx - 0.04), y + dy * (sy - 0.04), 0.025, 0.025, h - 0.04, material)

    def xml(self) -> str:
        w, d = self.width, self.depth
        textures = sorted({t for t, *_ in self.materials.values() if t})
        assets = [f'<texture name="{t}" type="2d" file="{t}.png"/>' for t in textures]
        for name, (texture, repeat, rgba, specular) in self.materials.items():
            look = f'texture="{texture}" texrepeat="{repeat[0]:g} {repeat[1]:g}"' if texture else f'rgba="{rgba}"'
            assets.append(f'<material name="{name}" {look} specular="{specular:g}"/>')
        assets += [f'<mesh name="{m}" file="{m}.obj"/>' for m in sorted(self.meshes)]
        assets.append('<texture name="sky" type="skybox" builtin="gradient" rgb1="0.8 0.85 0.9" '
                      'rgb2="0.4 0.45 0.5" width="32" height="32"/>')
        lights = [f'<light pos="{x:g} {y:g} {WALL_HEIGHT - 0.1:g}" dir="0 0 -1" diffuse="0.45 0.45 0.42" '
                  f'specular="0.1 0.1 0.1" attenuation="1 0 0" castshadow="true"/>'
                  for x in (w / 4, 3 * w / 4) for y in (d / 2,)]
        body = "\n    ".join(lights + [
            f'<geom name="floor" type="plane" pos="{w / 2:g} {d / 2:g} 0" size="{w / 2:g} {d / 2:g} 0.1" '
            f'material="floor"/>',
            f'<geom name="ceiling" type="plane" pos="{w / 2:g} {d / 2:g} {WALL_HEIGHT:g}" euler="180 0 0" '
            f'size="{w / 2:g} {d / 2:g} 0.1" material="ceiling" contype="0" conaffinity="0"/>',
        ] + self.geoms)
        return f"""<!-- Generated by tools/make_scenes.py: edit that script, not this file. -->
<mujoco model="{self.name}">
  <compiler meshdir="meshes" texturedir="textures"/>
  <visual>
    <global offwidth="256" offheight="256"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25" specular="0 0 0"/>
  </visual>
  <custom>
    <numeric name="gridnav_grid_step" data="{self.step:g}"/>
  </custom>
  <asset>
    {chr(10).join('    ' + a for a in assets).strip()}
  </asset>
  <worldbody>
    {body}
  </worldbody>
</mujoco>
"""


def kitchen() -> Room:
    r = Room("kitchen", 8.0, 5.5, step=0.5, floor="tiles_kitchen", wall="plaster_yellow", floor_repeat=(8, 5.5))
    r.material("counter", "marble", repeat=(2, 1))
    r.material("cabinet", "wood_light")
    r.material("steel", None, rgba="0.75 0.77 0.8 1", specular=0.6)
    r.material("table", "wood_dark")
    r.material("leaf", None, rgba="0.2 0.5 0.2 1")
    # counters along the west and north walls, with an oven and a fridge
    r.box("counter_west", 0.3, 2.5, 0.3, 1.5, 0.9, "cabinet")
    r.box("counter_west_top", 0.3, 2.5, 0.32, 1.52, 0.04, "counter", z=0.9)
    r.box("counter_north", 3.0, 5.2, 1.5, 0.3, 0.9, "cabinet")
    r.box("counter_north_top", 3.0, 5.2, 1.52, 0.32, 0.04, "counter", z=0.9)
    r.box("oven", 2.0, 5.2, 0.3, 0.29, 0.85, "steel")
    r.box("fridge", 5.25, 5.15, 0.35, 0.35, 1.9, "steel")
    r.box("pantry", 7.75, 3.75, 0.25, 0.75, 2.0, "cabinet")
    # a kitchen island the robot must go round
    r.box("island", 3.0, 2.5, 1.0, 0.45, 0.9, "cabinet")
    r.box("island_top", 3.0, 2.5, 1.05, 0.5, 0.04, "counter", z=0.9)
    # a dining table with chairs in the south-east, a plant in the corner
    r.table("dining", 5.5, 1.25, 0.6, 0.45, "table")
    for k, (x, y, yaw) in enumerate(((4.6, 1.25, 0), (6.4, 1.25, 180), (5.5, 0.45, 90))):
        r.mesh(f"chair_{k}", "chair", x, y, "table", yaw=yaw)
    r.mesh("plant", "plant", 0.3, 0.3, "leaf")
    r.box("bin", 6.75, 3.25, 0.2, 0.2, 0.6, "steel")
    r.box("trolley", 1.75, 1.25, 0.3, 0.2, 0.8, "steel")
    return r


def living_room() -> Room:
    r = Room("living_room", 6.0, 4.5, step=0.5, floor="wood_light", wall="wallpaper", floor_repeat=(3, 3))
    r.material("sofa", "fabric_red")
    r.material("chair", "fabric_blue")
    r.material("wood", "wood_dark")
    r.material("tv", None, rgba="0.05 0.05 0.05 1", specular=0.8)
    r.material("leaf", None, rgba="0.25 0.55 0.25 1")
    r.material("rug", "carpet_green", repeat=(2, 2))
    r.box("rug", 3.0, 2.25, 1.2, 0.9, 0.01, "rug")
    r.box("sofa_seat", 3.0, 0.45, 1.1, 0.4, 0.45, "sofa")
    r.box("sofa_back", 3.0, 0.12, 1.1, 0.12, 0.85, "sofa")
    r.box("coffee_table", 3.0, 1.75, 0.55, 0.3, 0.42, "wood")
    r.box("tv_stand", 3.0, 4.3, 0.9, 0.2, 0.5, "wood")
    r.box("tv", 3.0, 4.35, 0.7, 0.03, 0.45, "tv", z=0.5)
    r.mesh("armchair", "armchair", 0.6, 2.5, "chair", yaw=0)
    r.box("bookshelf", 5.8, 2.75, 0.2, 0.75, 1.8, "wood")
    r.mesh("lamp", "lamp", 5.6, 0.4, "wood")
    r.mesh("plant", "plant", 0.35, 4.15, "leaf")
    r.box("side_table", 1.5, 3.75, 0.25, 0.25, 0.6, "wood")
    return r


def bathroom() -> Room:
    r = Room("bathroom", 4.0, 3.2, step=0.4, floor="tiles_blue", wall="tiles_white", floor_repeat=(4, 3))
    r.material("porcelain", None, rgba="0.95 0.95 0.93 1", specular=0.5)
    r.material("cabinet", "wood_light")
    r.material("glass", None, rgba="0.7 0.85 0.9 0.6", specular=0.9)
    r.mesh("bathtub", "bathtub", 0.85, 2.8, "porcelain")
    r.mesh("toilet", "toilet", 3.7, 2.8, "porcelain", yaw=-90)
    r.mesh("sink", "sink", 3.7, 1.4, "porcelain")
    r.box("cabinet", 2.0, 0.2, 0.5, 0.2, 0.8, "cabinet")
    r.box("screen", 2.2, 1.7, 0.03, 0.5, 1.8, "glass")   # a partition between bath and toilet
    r.box("hamper", 0.3, 0.3, 0.2, 0.2, 0.6, "cabinet")
    return r


def tiny_bathroom() -> Room:
    r = Room("tiny_bathroom", 3.2, 2.4, step=0.4, floor="tiles_white", wall="marble", floor_repeat=(3, 3))
    r.material("porcelain", None, rgba="0.97 0.97 0.97 1", specular=0.5)
    r.material("tray", None, rgba="0.8 0.82 0.85 1")
    r.material("towel", "fabric_blue")
    r.mesh("toilet", "toilet", 2.95, 0.4, "porcelain", yaw=180)
    r.mesh("sink", "sink", 0.3, 2.1, "porcelain")
    r.box("shower_tray", 2.8, 2.0, 0.4, 0.4, 0.08, "tray")
    r.box("shower_wall", 2.38, 2.0, 0.02, 0.4, 1.9, "tray")
    r.box("laundry_basket", 1.4, 1.0, 0.15, 0.15, 0.5, "towel")
    r.box("towel_rack", 0.25, 0.7, 0.25, 0.15, 1.0, "towel")
    return r


def office_corridor() -> Room:
    r = Room("office_corridor", 10.0, 2.5, step=0.5, floor="carpet_grey", wall="plaster", floor_repeat=(10, 3))
    r.material("door", "wood_dark")
    r.material("metal", None, rgba="0.55 0.57 0.6 1", specular=0.4)
    r.material("blue", None, rgba="0.3 0.45 0.8 1")
    r.material("leaf", None, rgba="0.2 0.5 0.25 1")
    r.material("printer", None, rgba="0.85 0.85 0.85 1")
    for k, x in enumerate((1.5, 4.0, 6.5, 9.0)):   # doors in both walls (flat panels, no obstacle)
        side = 2.48 if k % 2 else 0.02
        r.box(f"door_{k}", x, side, 0.45, 0.02, 2.0, "door")
    r.mesh("water_cooler", "water_cooler", 2.75, 2.25, "blue")
    r.box("printer", 5.25, 0.3, 0.3, 0.3, 1.0, "printer")
    r.box("bench", 7.75, 2.25, 0.7, 0.25, 0.45, "metal")
    r.mesh("plant_0", "plant", 0.3, 0.3, "leaf")
    r.mesh("plant_1", "plant", 9.7, 2.2, "leaf")
    r.box("cabinet", 4.25, 1.25, 0.25, 0.25, 1.2, "metal")   # a filing cabinet in the middle: go round it
    r.box("notice_board", 6.0, 2.47, 0.6, 0.02, 0.8, "blue", z=1.0)
    return r


def common_room() -> Room:
    r = Room("common_room", 6.0, 6.0, step=0.5, floor="wood_dark", wall="bricks", floor_repeat=(4, 4))
    r.material("table", "wood_light")
    r.material("sofa", "fabric_blue")
    r.material("pillar", "plaster")
    r.material("vending", None, rgba="0.8 0.15 0.15 1", specular=0.5)
    r.material("leaf", None, rgba="0.25 0.5 0.2 1")
    r.material("chair", "fabric_red")
    for k, (x, y) in enumerate(((2.0, 2.0), (4.0, 4.0))):
        r.box(f"pillar_{k}", x, y, 0.2, 0.2, WALL_HEIGHT, "pillar")
    r.mesh("table_0", "round_table", 1.5, 4.5, "table")
    r.mesh("table_1", "round_table", 4.5, 1.5, "table")
    for k, (x, y, yaw) in enumerate(((0.75, 4.5, 0), (2.25, 4.5, 180), (4.5, 0.75, 90), (4.5, 2.25, -90))):
        r.mesh(f"chair_{k}", "chair", x, y, "chair", yaw=yaw)
    r.box("sofa_seat", 3.0, 5.6, 1.0, 0.35, 0.45, "sofa")
    r.box("sofa_back", 3.0, 5.85, 1.0, 0.12, 0.85, "sofa")
    r.box("vending", 5.6, 5.5, 0.35, 0.4, 1.8, "vending")
    r.mesh("plant", "plant", 0.35, 0.35, "leaf")
    r.mesh("armchair", "armchair", 5.5, 3.0, "sofa", yaw=180)
    return r


ROOMS = (kitchen, living_room, bathroom, tiny_bathroom, office_corridor, common_room)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "scenes")
    args = parser.parse_args()
    write_textures(args.out / "textures")
    write_meshes(args.out / "meshes")
    for make in ROOMS:
        room = make()
        (args.out / f"{room.name}.xml").write_text(room.xml())
        print(f"wrote {args.out / room.name}.xml")


if __name__ == "__main__":
    main()
