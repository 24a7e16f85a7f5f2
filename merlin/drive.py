"""A trained policy driving the robot in the live MuJoCo scene, at continuous poses.

The grid file says where the robot may start and end (its states), what the camera is (size,
field of view, height, shadows, from the file's metadata and provenance) and the target's
view (view 0 of the target state). Each step renders the camera live at the robot's actual
pose, the policy acts on that view and the target's, and the action is executed with
actuation error (:mod:`gridnav.motion`); a move that runs into the scene's collision geometry
leaves the robot where it was and counts as a collision. The target is reached within
``pos_tolerance`` (default α/2) and ``yaw_tolerance`` degrees (default 45) of its pose.

This module is the episode loop (:func:`drive_episode`, :class:`LiveScene`); the ``gridnav
drive`` command and its reports are issue 13's next step.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gridnav.errors import GridnavError


@dataclass
class Episode:
    """One drive: the actions taken, the poses visited (``poses[0]`` the start), collisions,
    whether the target was reached, and the final position and heading error."""

    start: int
    target: int
    actions: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    collisions: int = 0
    success: bool = False
    position_error_m: float = float("nan")
    heading_error_deg: float = float("nan")


class LiveScene:
    """The scene a grid file was rendered from, live: its camera and its collision probe, with
    the file's camera settings (size, field of view, height, shadows) and robot radius."""

    def __init__(self, scene, grid):
        from gridnav.render import ViewRenderer, select_gl
        from gridnav.robot import DEFAULT_ROBOT_HEIGHT_M, DEFAULT_ROBOT_RADIUS_M
        from gridnav.scene import CollisionProbe, load_model

        options = grid.provenance.get("options", {})
        if grid.source != "sim" or not options:
            raise GridnavError(f"{grid.path}: was not rendered by gridnav render-scene, so its scene's camera is "
                               f"unknown; drive needs the grid file of the scene")
        select_gl(options.get("gl", "auto") if options.get("gl") in ("egl", "osmesa") else "auto")
        self.radius = float(options.get("robot_radius", DEFAULT_ROBOT_RADIUS_M))
        self.camera_height = float(grid.camera.height_m)
        self.probe = CollisionProbe(scene, robot_radius=self.radius,
                                    robot_height=float(options.get("robot_height", DEFAULT_ROBOT_HEIGHT_M)),
                                    sweep_length=grid.grid_step_m)
        width, height = grid.image_size[1], grid.image_size[0]
        self.renderer = ViewRenderer(load_model(scene), width, height, grid.camera.fovy_deg,
                                     shadows=bool(options.get("shadows", False)))

    def view(self, pose) -> np.ndarray:
        return self.renderer.render(float(pose[0]), float(pose[1]), float(pose[2]), self.camera_height)

    def close(self):
        self.renderer.close()


def drive_episode(policy, live: LiveScene, grid, start: int, target: int, *, actuation, rng, max_steps: int,
                  pos_tolerance: float | None = None, yaw_tolerance: float = 45.0) -> Episode:
    """Drive ``policy`` (a :class:`merlin.policy.Policy`) from state ``start`` toward state
    ``target`` of ``grid`` in ``live`` for at most ``max_steps`` actions."""
    from gridnav.motion import blocked, move, pose_error

    tolerance = grid.grid_step_m / 2 if pos_tolerance is None else pos_tolerance
    goal_pose = grid.pose[target].astype(np.float64)
    with grid.reading():
        goal_view = grid.rgb[target, 0]
    pose = grid.pose[start].astype(np.float64)
    episode = Episode(start=int(start), target=int(target), poses=[pose.copy()])
    for _ in range(max_steps):
        decision = policy.act(live.view(pose), goal_view)
        after = move(pose, decision.index, grid.grid_step_m, actuation, rng)
        if blocked(live.probe, pose, after, live.radius):
            episode.collisions += 1
        else:
            pose = after
        episode.actions.append(decision.index)
        episode.poses.append(pose.copy())
        distance, turn = pose_error(pose, goal_pose)
        if distance <= tolerance and turn <= yaw_tolerance:
            episode.success = True
            break
    episode.position_error_m, episode.heading_error_deg = pose_error(pose, goal_pose)
    return episode


def open_grid(path):
    """The grid file of a scene, opened for driving."""
    from gridnav.dataset import GridFile

    if not Path(path).is_file():
        raise GridnavError(f"{path}: no such grid file")
    return GridFile(path)
