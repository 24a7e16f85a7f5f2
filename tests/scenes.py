"""Tiny inline MJCF scenes for the scene and rendering tests."""

#: A 2 m x 1.5 m room (cells of 0.5 m centred at 0.25, 0.75, ...): a crate fills cell (2, 1),
#: a thin rail between cells (0, 0) and (1, 0) blocks that move only, and a lamp above the
#: robot, a rug on the floor and a visual-only box block nothing.
ROOM = """
<mujoco>
  <visual><global offwidth="64" offheight="64"/></visual>
  <asset>
    <texture name="tiles" type="2d" builtin="checker" rgb1=".8 .8 .8" rgb2=".3 .3 .3" width="32" height="32"/>
    <material name="tiles" texture="tiles" texrepeat="4 3"/>
  </asset>
  <worldbody>
    <light pos="1 0.75 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" pos="1 0.75 0" size="1 0.75 0.1" material="tiles"/>
    <geom type="box" pos="-0.05 0.75 0.5" size="0.05 0.85 0.5" rgba=".9 .6 .3 1"/>
    <geom type="box" pos="2.05 0.75 0.5" size="0.05 0.85 0.5" rgba=".3 .6 .9 1"/>
    <geom type="box" pos="1 -0.05 0.5" size="1.1 0.05 0.5" rgba=".6 .9 .3 1"/>
    <geom type="box" pos="1 1.55 0.5" size="1.1 0.05 0.5" rgba=".9 .3 .6 1"/>
    <geom name="crate" type="box" pos="1.25 0.75 0.2" size="0.1 0.1 0.2" rgba="1 0 0 1"/>
    <geom name="rail" type="box" pos="0.5 0.25 0.2" size="0.02 0.1 0.2" rgba="0 0 1 1"/>
    <geom name="lamp" type="sphere" pos="0.25 1.25 1.5" size="0.2" rgba="1 1 0 1"/>
    <geom name="rug" type="box" pos="1.75 1.25 0.005" size="0.2 0.2 0.005" rgba="0 1 0 1"/>
    <geom name="ghost" type="box" pos="1.75 0.25 0.2" size="0.2 0.2 0.2" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
"""

#: ROOM's free cells, row j = 2 (top) first, as in a plan drawn with y up.
ROOM_FREE_TOP_DOWN = [
    [1, 1, 1, 1],
    [1, 1, 0, 1],
    [1, 1, 1, 1],
]


def write_scene(folder, text=ROOM, name="room.xml"):
    path = folder / name
    path.write_text(text)
    return path
