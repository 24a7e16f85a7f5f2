import numpy as np
import pytest

from gridnav.errors import GridnavError
from gridnav.sim.scene import scene_grid
from scenes import ROOM, ROOM_FREE_TOP_DOWN, write_scene


def test_free_space_from_collision_geometry(tmp_path):
    grid = scene_grid(write_scene(tmp_path))
    np.testing.assert_array_equal(grid.free.T[::-1], ROOM_FREE_TOP_DOWN)
    assert grid.origin == (0.25, 0.25) and grid.grid_step_m == 0.5 and grid.floor_geom == "floor"
    # the rail blocks the move between (0, 0) and (1, 0) and nothing else
    np.testing.assert_array_equal(grid.blocked, [[0, 0, 1, 0]])


def test_robot_size_matters(tmp_path):
    path = write_scene(tmp_path)
    # a robot of 1.6 m across fits nowhere in a 2 m x 1.5 m room
    with pytest.raises(GridnavError, match="no free cell"):
        scene_grid(path, robot_radius=0.8)
    # a robot taller than 1.3 m hits the lamp above cell (0, 2)
    assert not scene_grid(path, robot_height=1.5).free[0, 2]
    # the rail lies across the path between the two cells: even a thin robot cannot pass
    np.testing.assert_array_equal(scene_grid(path, robot_radius=0.05).blocked, [[0, 0, 1, 0]])


def test_scene_defaults_from_custom_numerics(tmp_path):
    text = ROOM.replace("<worldbody>", '<custom><numeric name="gridnav_grid_step" data="0.25"/></custom><worldbody>')
    grid = scene_grid(write_scene(tmp_path, text))
    assert grid.grid_step_m == 0.25 and grid.free.shape == (8, 6)


def test_bad_scenes(tmp_path):
    with pytest.raises(GridnavError, match="MuJoCo cannot load the scene"):
        scene_grid(write_scene(tmp_path, "<mujoco><worldbody><geom type='box'</worldbody></mujoco>", "bad.xml"))
    missing_mesh = ROOM.replace("<worldbody>", '<asset><mesh name="m" file="nowhere.stl"/></asset><worldbody>')
    with pytest.raises(GridnavError, match=r"nowhere\.stl"):
        scene_grid(write_scene(tmp_path, missing_mesh, "mesh.xml"))
    two_planes = ROOM.replace('name="floor" ', "").replace(
        "<worldbody>", '<worldbody><geom type="plane" pos="0 0 2" size="1 1 .1"/>')
    with pytest.raises(GridnavError, match="--floor-geom"):
        scene_grid(write_scene(tmp_path, two_planes, "planes.xml"))
    with pytest.raises(GridnavError, match="no geom named 'carpet'"):
        scene_grid(write_scene(tmp_path), floor_geom="carpet")
    with pytest.raises(GridnavError, match="no such scene file"):
        scene_grid(tmp_path / "absent.xml")


def test_the_collision_probe_answers_anywhere_not_only_at_cell_centres(tmp_path):
    """What scene_grid asks at cell centres, a robot driving the scene continuously can ask at
    any pose: off-centre spots next to the crate, and sweeps across the rail at any heading."""
    from gridnav.sim.scene import CollisionProbe

    probe = CollisionProbe(write_scene(tmp_path), robot_radius=0.18, sweep_length=0.5)
    assert probe.disc_clear(0.25, 0.75) and not probe.disc_clear(1.25, 0.75)  # a free cell; the crate's
    assert probe.disc_clear(0.9, 0.75) and not probe.disc_clear(1.0, 0.75)  # 7 cm clear of the crate; 3 cm into it
    assert not probe.sweep_clear(0.5, 0.25, 0.0)  # across the rail, as the blocked grid move
    assert probe.sweep_clear(0.5, 0.75, 0.0)  # one row up, where the rail does not reach
    assert not probe.sweep_clear(0.5, 0.25, 0.3)  # across it at another heading too
