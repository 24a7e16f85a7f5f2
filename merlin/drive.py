"""A trained policy driving the robot in the live MuJoCo scene, at continuous poses.

The grid file says where the robot may start and end (its states), what the camera is (size,
field of view, height, shadows, from the file's metadata and provenance) and the target's
view (view 0 of the target state). Each step renders the camera live at the robot's actual
pose, the policy acts on that view and the target's, and the action is executed with
actuation error (:mod:`gridnav.motion`); a move that runs into the scene's collision geometry
leaves the robot where it was and counts as a collision. The target is reached within
``pos_tolerance`` (default α/2) and ``yaw_tolerance`` degrees (default 45) of its pose.

:func:`run_drive` is ``gridnav drive``: episodes at several drift levels, the same starts and
targets at each, reported as ``drive.json`` and ``drive.md``.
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
        from gridnav.render import GL_BACKENDS, ViewRenderer, select_gl
        from gridnav.robot import DEFAULT_ROBOT_HEIGHT_M, DEFAULT_ROBOT_RADIUS_M
        from gridnav.scene import CollisionProbe, load_model

        options = grid.provenance.get("options", {})
        if grid.source != "sim" or not options:
            raise GridnavError(f"{grid.path}: was not rendered by gridnav render-scene, so its scene's camera is "
                               f"unknown; drive needs the grid file of the scene")
        select_gl(options["gl"] if options.get("gl") in GL_BACKENDS else "auto")  # the file's backend, if named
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


def run_drive(run, scene, out, *, episodes: int = 20, drift=(0.0, 1.0, 2.0), actuation=None, seed: int = 0,
              greedy: bool = False, env: int | None = None, start: int | None = None, target: int | None = None,
              pos_tolerance: float | None = None, yaw_tolerance: float = 45.0, max_steps: int | None = None,
              echo=print) -> dict:
    """``episodes`` drives of the run's policy in ``scene`` at each drift level (the same starts
    and targets at every level), written as OUT/drive.json and OUT/drive.md; returns the report."""
    from gridnav.dataset import GridFile
    from gridnav.motion import Actuation
    from gridnav.outputs import atomic_outputs

    from .policy import Policy

    actuation = actuation or Actuation()
    policy = Policy.load(run, greedy=greedy, seed=seed)
    files = list(policy.config.data)
    names = []
    for path in files:
        with GridFile(path) as f:
            names.append(f.env_name)
    if env is None:
        if Path(scene).stem not in names:
            raise GridnavError(f"{scene}: the run {run} was trained on {', '.join(names)}, none named like this "
                               f"scene; pass --env I (the environment's position in the run's training files)")
        env = names.index(Path(scene).stem)
    if not 0 <= env < len(files):
        raise GridnavError(f"--env {env}: the run {run} has {len(files)} environments (0..{len(files) - 1})")
    policy.env_index = env
    grid = open_grid(files[env])
    live = LiveScene(scene, grid)
    try:
        distances = grid.shortest_path[()]
        rng = np.random.default_rng(seed)
        pairs = []
        for _ in range(episodes):
            goal = int(target if target is not None else rng.integers(grid.num_states))
            if start is not None:
                begin = int(start)
            else:
                reachable = np.flatnonzero(distances[:, goal] > 0)
                if not len(reachable):
                    raise GridnavError(f"{files[env]}: no state can reach target {goal}")
                begin = int(reachable[rng.integers(len(reachable))])
            if distances[begin, goal] <= 0:
                raise GridnavError(f"{files[env]}: state {goal} cannot be reached from state {begin}")
            pairs.append((begin, goal))
        levels = []
        for level in drift:
            moving = np.random.default_rng([seed, round(1000 * level)])
            drives = [drive_episode(policy, live, grid, b, g, actuation=actuation.scaled(level), rng=moving,
                                    max_steps=max_steps or policy.config.max_steps, pos_tolerance=pos_tolerance,
                                    yaw_tolerance=yaw_tolerance) for b, g in pairs]
            shortest = [int(distances[e.start, e.target]) for e in drives]
            levels.append({
                "drift": level, "episodes": len(drives),
                "success_pct": 100 * float(np.mean([e.success for e in drives])),
                "episode_length": float(np.mean([len(e.actions) for e in drives])),
                "collisions": float(np.mean([e.collisions for e in drives])),
                "spl": float(np.mean([e.success * d / max(len(e.actions), d) for e, d in zip(drives, shortest)])),
                "final_position_error_m": float(np.mean([e.position_error_m for e in drives])),
                "final_heading_error_deg": float(np.mean([e.heading_error_deg for e in drives])),
                "drives": [{"start": e.start, "target": e.target, "actions": e.actions, "collisions": e.collisions,
                            "success": e.success, "poses": np.round(np.array(e.poses), 4).tolist()}
                           for e in drives],
            })
            echo(f"drift {level:g}: {levels[-1]['success_pct']:.1f}% success, {levels[-1]['collisions']:.2f} "
                 f"collisions per episode")
    finally:
        live.close()
        grid.close()
    report = {"run": str(run), "scene": str(scene), "env": env, "env_name": names[env], "greedy": greedy,
              "seed": seed, "actuation": {"translation": actuation.translation, "heading_deg": actuation.heading_deg,
                                          "bias_deg": actuation.bias_deg},
              "pos_tolerance_m": pos_tolerance if pos_tolerance is not None else grid.grid_step_m / 2,
              "yaw_tolerance_deg": yaw_tolerance, "levels": levels}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = ["| drift | episodes | success % | avg. episode length | collisions | SPL | final position error (m) | "
            "final heading error (°) |", "|" + " --- |" * 8]
    rows += [f"| {r['drift']:g} | {r['episodes']} | {r['success_pct']:.1f} | {r['episode_length']:.1f} | "
             f"{r['collisions']:.2f} | {r['spl']:.3f} | {r['final_position_error_m']:.3f} | "
             f"{r['final_heading_error_deg']:.1f} |" for r in levels]
    note = (f"{run} driving {scene} ({names[env]}) live, {'greedy' if greedy else 'sampled'} actions, seed {seed}; "
            f"actuation at drift 1: step length ±{100 * actuation.translation:g}% of α, heading ±"
            f"{actuation.heading_deg:g}° and {actuation.bias_deg:g}° drift per action (every term times the level).")
    with atomic_outputs([out / "drive.json", out / "drive.md"]) as (json_tmp, md_tmp):
        import json

        json_tmp.write_text(json.dumps(report, separators=(",", ":")))  # compact: every pose of every drive
        md_tmp.write_text(note + "\n\n" + "\n".join(rows) + "\n")
    return report
