"""A trained policy driving the robot in the live MuJoCo scene, at continuous poses.

The grid file says where the robot may start and end (its states), what the camera is (size,
field of view, height, shadows, from the file's metadata and provenance) and the target's
view (view 0 of the target state). Each step renders the camera live at the robot's actual
pose, the policy acts on that view and the target's, and the action is executed with
actuation error (:mod:`gridnav.sim.motion`); a move that runs into the scene's collision geometry
leaves the robot where it was and counts as a collision. The target is reached within
``pos_tolerance`` (default α/2) and ``yaw_tolerance`` degrees (default 45) of its pose.

:func:`run_drive` is ``gridnav drive``: episodes at several drift levels, the same starts and
targets at each, reported as ``drive.json`` and ``drive.md``, the trajectories drawn over the
top-down map in ``drive.png`` and, with ``video``, the first episodes of each level as
``drive.mp4`` (:class:`DriveVideo`). Beside the true pose each drive keeps the *nominal* one:
the grid state the same actions reach with exact motion (a move the grid blocks leaves it),
i.e. where the robot would believe it is from its commands alone.
"""

import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from gridnav.data import preview as look  # the maps' visual language
from gridnav.data.dataset import GridFile
from gridnav.data.schema import ACTION_NAMES, FORWARD, TURN_LEFT, TURN_RIGHT
from gridnav.errors import GridnavError
from gridnav.outputs import atomic_outputs, check_output, check_output_folder, file_sha256, output_folder
from gridnav.robot import DEFAULT_ROBOT_HEIGHT_M, DEFAULT_ROBOT_RADIUS_M
from gridnav.sim.motion import Actuation, blocked, move, pose_error

from .report import markdown

#: Turns in a row that count as looking around: on the grid two turns in a row are never
#: shorter than one turn the other way, so three or more mean the robot turns on the spot
#: until it recognises a view (the relocalising the paper's TurtleBot showed).
TURN_BURST = 3
#: The per-drive counts of :func:`behaviour`, averaged per drift level.
BEHAVIOURS = ("turns_pct", "turn_bursts", "longest_stride", "longest_push")
#: Blocked moves in a row that count a drive as pinned against an obstacle.
PINNED = 20


@dataclass
class Episode:
    """One drive: the actions taken, the poses visited (``poses[0]`` the start), collisions,
    whether the target was reached, the final position and heading error, and the nominal grid
    state after each action (``nominal[0]`` the start)."""

    start: int
    target: int
    actions: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    nominal: list = field(default_factory=list)  # grid states the same actions reach with exact motion
    collisions: int = 0
    success: bool = False
    position_error_m: float = float("nan")
    heading_error_deg: float = float("nan")


class LiveScene:
    """The scene a grid file was rendered from, live: its camera and its collision probe, with
    the file's camera settings (size, field of view, height, shadows) and robot radius."""

    def __init__(self, scene, grid):
        from gridnav.sim.render import GL_BACKENDS, ViewRenderer, select_gl  # MuJoCo: after the GL is chosen
        from gridnav.sim.scene import CollisionProbe, load_model

        options = grid.provenance.get("options", {})
        if grid.source != "sim" or not options:
            raise GridnavError(f"{grid.path}: was not rendered by gridnav render-scene, so its scene's camera is "
                               f"unknown; drive needs the grid file of the scene")
        recorded = grid.provenance.get("scene_sha256")
        if recorded and file_sha256(scene) != recorded:
            raise GridnavError(f"{scene}: not the scene {grid.path} was rendered from (its SHA-256 differs from the "
                               f"one in the file's provenance, of {grid.provenance.get('scene_file', 'the scene')}); "
                               f"pass that scene, or render the grid file again from this one")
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
                  pos_tolerance: float | None = None, yaw_tolerance: float = 45.0, record=None) -> Episode:
    """Drive ``policy`` (a :class:`merlin.policy.Policy`) from state ``start`` toward state
    ``target`` of ``grid`` in ``live`` for at most ``max_steps`` actions. ``record(view,
    episode, action)``, when given, sees each live view with the action taken on it (the pose
    it was seen from is ``episode.poses[-1]``) and the last view with action ``None``."""
    tolerance = grid.grid_step_m / 2 if pos_tolerance is None else pos_tolerance
    goal_pose = grid.pose[target].astype(np.float64)
    with grid.reading():
        goal_view = grid.rgb[target, 0]
    next_state = grid.next_state[()]
    pose = grid.pose[start].astype(np.float64)
    episode = Episode(start=int(start), target=int(target), poses=[pose.copy()], nominal=[int(start)])
    for _ in range(max_steps):
        view = live.view(pose)
        decision = policy.act(view, goal_view)
        if record is not None:
            record(view, episode, decision.index)
        after = move(pose, decision.index, grid.grid_step_m, actuation, rng)
        if blocked(live.probe, pose, after, live.radius):
            episode.collisions += 1
        else:
            pose = after
        nominal = int(next_state[episode.nominal[-1], decision.index])
        episode.actions.append(decision.index)
        episode.poses.append(pose.copy())
        episode.nominal.append(nominal if nominal >= 0 else episode.nominal[-1])
        distance, turn = pose_error(pose, goal_pose)
        if distance <= tolerance and turn <= yaw_tolerance:
            episode.success = True
            break
    if record is not None:
        record(live.view(pose), episode, None)
    episode.position_error_m, episode.heading_error_deg = pose_error(pose, goal_pose)
    return episode


def behaviour(actions, poses) -> dict:
    """How a drive moved (``poses[i + 1]`` the pose after ``actions[i]``): the share of turns
    (%), the bursts of :data:`TURN_BURST` or more turns in a row, the longest straight stride
    (forward steps in a row that moved the robot) and the longest push (moves in a row that
    the scene blocked)."""
    xy = np.asarray(poses, dtype=float)[:, :2]
    moved = np.any(xy[1:] != xy[:-1], axis=1) if len(actions) else np.zeros(0, bool)
    bursts = turning = stride = push = longest_stride = longest_push = 0
    for a, went in zip(actions, moved):
        turning = turning + 1 if a in (TURN_LEFT, TURN_RIGHT) else 0
        bursts += turning == TURN_BURST
        stride = stride + 1 if a == FORWARD and went else 0
        push = push + 1 if a not in (TURN_LEFT, TURN_RIGHT) and not went else 0
        longest_stride, longest_push = max(longest_stride, stride), max(longest_push, push)
    turns = [a in (TURN_LEFT, TURN_RIGHT) for a in actions]
    return {"turns_pct": 100 * float(np.mean(turns)) if actions else 0.0, "turn_bursts": bursts,
            "longest_stride": longest_stride, "longest_push": longest_push}


#: Drives drawn per drift level in drive.png (the report keeps every one): more overlap into a tangle.
DRAWN_DRIVES = 10


def _pose_marker(image, frame, pose, colour, size):
    u, v = frame.pixel(float(pose[0]), float(pose[1]))
    tip = (round(u + size * np.cos(pose[2])), round(v - size * np.sin(pose[2])))
    cv2.circle(image, (u, v), max(2, size // 2), colour, -1, cv2.LINE_AA)
    cv2.line(image, (u, v), tip, colour, max(1, size // 4), cv2.LINE_AA)


def _path(image, frame, poses, colour, thickness=1):
    points = np.array([frame.pixel(float(p[0]), float(p[1])) for p in poses], dtype=np.int32)
    cv2.polylines(image, [points.reshape(-1, 1, 2)], False, colour, thickness, cv2.LINE_AA)


def trajectory_plot(grid, levels, side: int = 360, drawn: int = DRAWN_DRIVES) -> np.ndarray:
    """(H, W, 3) BGR: one top-down map per drift level, with axes in metres, and the true
    paths of its first ``drawn`` drives (half transparent, so that overlaps read as density),
    blue where a drive reached its target and red where not, a black dot at each start and a
    magenta ring at each target (:mod:`gridnav.data.preview`'s visual language); a legend below."""
    px = look.fitting_cell_px(grid.cell, side, smallest=6)
    frame, base = look.MapFrame.of(grid, px), look.top_down_map(grid, px)
    panels = []
    for level in levels:
        drives = level["drives"][:drawn]
        image = base.copy()
        overlay = image.copy()
        for drive in drives:
            _path(overlay, frame, np.asarray(drive["poses"]), look.REACHED if drive["success"] else look.MISSED,
                  max(2, px // 10))
        image = cv2.addWeighted(overlay, 0.65, image, 0.35, 0)
        for drive in drives:
            look.draw_start(image, frame.pixel(*drive["poses"][0][:2]), max(3, px // 7))
            goal = grid.pose[drive["target"]]
            look.draw_target(image, frame.pixel(float(goal[0]), float(goal[1])), float(goal[2]), max(4, px // 4))
        panel = look.with_axes(image, frame)
        title = np.full((62, panel.shape[1], 3), 255, dtype=np.uint8)
        cv2.putText(title, f"drift {level['drift']:g}: {level['success_pct']:.0f}% reached", (4, 18), look.FONT, 0.5,
                    look.TEXT, 1, cv2.LINE_AA)
        cv2.putText(title, f"{level['collisions']:.1f} collisions per drive", (4, 38), look.FONT, 0.45, look.TEXT, 1,
                    cv2.LINE_AA)
        count = len(level["drives"])
        cv2.putText(title, f"drawn: {len(drives)} of {count} drives" if count > len(drives) else f"{count} drives",
                    (4, 56), look.FONT, 0.4, look.TEXT, 1, cv2.LINE_AA)
        panels.append(np.vstack([title, panel]))
    gap = np.full((panels[0].shape[0], 10, 3), 255, dtype=np.uint8)
    row = np.hstack([part for panel in panels for part in (panel, gap)][:-1])
    key = look.legend((("dot", look.START, "start"), ("ring", look.TARGET, "target (tick: heading)"),
                       ("line", look.REACHED, "path, reached"), ("line", look.MISSED, "path, not reached"),
                       *look.MAP_LEGEND), row.shape[1])
    return np.vstack([row, key])


class DriveVideo:
    """An MP4 of drives, a frame per action: the live view | the target's view | the map with
    the start (black), the true path and pose (blue), the nominal grid pose (orange) and the
    target (magenta ring), a caption with the drift level, episode, step, action and collisions,
    and a legend. Written to a private
    temporary folder while driving and moved into the output by :meth:`finish`."""

    def __init__(self, grid, *, view_px: int = 192, fps: float = 4.0):
        self.grid, self.view_px, self.fps = grid, view_px, fps
        rows = int(grid.cell[:, 1].max() - grid.cell[:, 1].min()) + 3
        px = int(np.clip(view_px // rows, 4, 48))
        self.frame, self.base = look.MapFrame.of(grid, px), look.top_down_map(grid, px)
        self.folder = tempfile.TemporaryDirectory(prefix="gridnav-drive-")
        self.path = Path(self.folder.name) / "drive.mp4"
        self.writer = None
        self.frames = 0
        self.caption = ""
        self.key = None  # the legend strip under every frame

    def begin(self, caption: str):
        """The episode that the next frames show, named in their caption."""
        self.caption = caption

    def __call__(self, view, episode, action):
        target = self.grid.rgb[episode.target, 0]
        size = (self.view_px, round(self.view_px * view.shape[0] / view.shape[1]))
        live = cv2.resize(cv2.cvtColor(view, cv2.COLOR_RGB2BGR), size, interpolation=cv2.INTER_NEAREST)
        goal = cv2.resize(cv2.cvtColor(target, cv2.COLOR_RGB2BGR), size, interpolation=cv2.INTER_NEAREST)
        chart = self.base.copy()
        px = self.frame.px
        goal_pose = self.grid.pose[episode.target]
        look.draw_target(chart, self.frame.pixel(float(goal_pose[0]), float(goal_pose[1])), float(goal_pose[2]),
                    max(4, px // 3))
        _path(chart, self.frame, episode.poses, look.REACHED, max(1, px // 10))
        look.draw_start(chart, self.frame.pixel(*episode.poses[0][:2]), max(3, px // 6))
        _pose_marker(chart, self.frame, self.grid.pose[episode.nominal[-1]], look.NOMINAL, px // 2)
        _pose_marker(chart, self.frame, episode.poses[-1], look.REACHED, px // 2)
        height = max(live.shape[0], chart.shape[0])
        width = live.shape[1] * 2 + chart.shape[1] + 20
        if self.key is None or self.key.shape[1] != width:  # the same for every frame: drawn once
            self.key = look.legend((("dot", look.START, "start"), ("ring", look.TARGET, "target"),
                                    ("line", look.REACHED, "true path and pose"),
                                    ("dot", look.NOMINAL, "nominal grid pose")), width)
        key = self.key
        canvas = np.full((height + 52 + key.shape[0], width, 3), 255, dtype=np.uint8)
        canvas[22:22 + live.shape[0], :live.shape[1]] = live
        canvas[22:22 + goal.shape[0], live.shape[1] + 10:2 * live.shape[1] + 10] = goal
        canvas[22:22 + chart.shape[0], 2 * live.shape[1] + 20:] = chart
        for x, label in ((0, "live view"), (live.shape[1] + 10, "target view"), (2 * live.shape[1] + 20, "map")):
            cv2.putText(canvas, label, (x + 2, 15), look.FONT, 0.42, look.TEXT, 1, cv2.LINE_AA)
        step = len(episode.actions)
        state = ACTION_NAMES[action] if action is not None else ("reached" if episode.success else "not reached")
        cv2.putText(canvas, f"{self.caption}  step {step}: {state}  collisions {episode.collisions}",
                    (4, height + 44), look.FONT, 0.45, look.TEXT, 1, cv2.LINE_AA)
        canvas[height + 52:] = key
        canvas = canvas[:canvas.shape[0] // 2 * 2, :canvas.shape[1] // 2 * 2]  # even sides for the codec
        if self.writer is None:
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps,
                                          (canvas.shape[1], canvas.shape[0]))
            if not self.writer.isOpened():
                raise GridnavError(f"{self.path}: OpenCV cannot write MP4 video here (no mp4v encoder)")
        self.writer.write(canvas)
        self.frames += 1

    def finish(self, tmp: Path):
        """Close the video and move it to ``tmp`` (the output's temporary)."""
        if self.writer is not None:
            self.writer.release()
            self.writer = None
        if not self.frames:
            raise GridnavError("--video: no episode was recorded")
        shutil.move(str(self.path), str(tmp))

    def close(self):
        if self.writer is not None:
            self.writer.release()
            self.writer = None
        self.folder.cleanup()


def open_grid(path):
    """The grid file of a scene, opened for driving."""
    if not Path(path).is_file():
        raise GridnavError(f"{path}: no such grid file")
    return GridFile(path)


#: The most drives ``gridnav drive`` makes per drift level (each renders up to t_lm live views).
MAX_EPISODES = 10_000


def drive_pairs(grid, episodes: int, rng, *, start: int | None = None, target: int | None = None,
                targets=None) -> list[tuple[int, int]]:
    """``episodes`` (start, target) pairs of ``grid``: each target ``target`` when given, else
    drawn from ``targets`` (the run's own for this environment) when given, else from every
    state; each start ``start`` when given, else a random state that reaches the target.
    Refused (:class:`GridnavError`, naming the option and the fix): a state outside the file,
    a start that is the target or cannot reach it, a target list no start reaches."""
    n = grid.num_states
    for option, value in (("--start", start), ("--target", target)):
        if value is not None and not 0 <= value < n:
            raise GridnavError(f"{option} {value}: {grid.path} has {n} states (0..{n - 1}); pass one of them")
    if targets is not None:
        outside = [t for t in targets if not 0 <= t < n]
        if outside:
            raise GridnavError(f"{grid.path}: the run's targets {outside} are not states of this file (0..{n - 1}); "
                               f"pass --target S or --any-target")
    if start is not None and start == target:
        raise GridnavError(f"--start {start} is the --target: a drive must start elsewhere; pass another --start "
                           f"or --target")
    distances = grid.shortest_path[()]
    if target is not None:
        pool = [int(target)]
    elif targets is not None:
        pool = [int(t) for t in targets]
    else:
        pool = list(range(n))
    if start is not None:
        pool = [g for g in pool if distances[start, g] > 0]
        if not pool:
            goal = target if target is not None else targets
            raise GridnavError(f"{grid.path}: state {goal} cannot be reached from --start {start}; pass a start "
                               f"that reaches it")
    else:
        pool = [g for g in pool if (distances[:, g] > 0).any()]
        if not pool:
            raise GridnavError(f"{grid.path}: no state can reach target {target if target is not None else targets}")
    pairs = []
    for _ in range(episodes):
        goal = pool[int(rng.integers(len(pool)))]
        if start is not None:
            begin = int(start)
        else:
            reachable = np.flatnonzero(distances[:, goal] > 0)
            begin = int(reachable[rng.integers(len(reachable))])
        pairs.append((begin, goal))
    return pairs


def run_drive(run, scene, out, *, episodes: int = 20, drift=(0.0, 1.0, 2.0), actuation=None, seed: int = 0,
              greedy: bool = False, env: int | None = None, start: int | None = None, target: int | None = None,
              any_target: bool = False, pos_tolerance: float | None = None, yaw_tolerance: float = 45.0,
              max_steps: int | None = None, video: int = 0, echo=print) -> dict:
    """``episodes`` drives of the run's policy in ``scene`` at each drift level (the same starts
    and targets at every level), written as OUT/drive.json, OUT/drive.md and OUT/drive.png, and
    with ``video`` > 0 the first ``video`` drives of every level as OUT/drive.mp4; returns the
    report. Targets: ``target`` when given, else the run's own fixed targets for this
    environment (a run trained with ``targets``) unless ``any_target``, else any state
    (:func:`drive_pairs`). Everything is checked before anything is made: a refused drive
    leaves no ``out`` folder."""

    from .policy import Policy  # torch, which the rest of this module does not need

    if not 1 <= episodes <= MAX_EPISODES:
        raise GridnavError(f"--episodes {episodes}: drive makes 1..{MAX_EPISODES:,} drives per drift level (each "
                           f"renders up to t_lm live views); pass fewer")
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
                               f"scene; pass --env-index I (the environment's position in the run's training files)")
        env = names.index(Path(scene).stem)
    if not 0 <= env < len(files):
        raise GridnavError(f"--env-index {env}: the run {run} has {len(files)} environments (0..{len(files) - 1})")
    policy.env_index = env
    own = policy.run_targets()
    out = Path(out)
    outputs = [out / "drive.json", out / "drive.md", out / "drive.png"] + ([out / "drive.mp4"] if video else [])
    check_output_folder(out)
    if out.is_dir():
        for path in outputs:  # before minutes of driving, not after
            check_output(path)
    grid = open_grid(files[env])
    live = recorder = None
    try:
        rng = np.random.default_rng(seed)
        pairs = drive_pairs(grid, episodes, rng, start=start, target=target,
                            targets=None if any_target else own)
        if target is not None:
            chosen = {"source": "--target", "states": [int(target)]}
        elif own is not None and not any_target:
            chosen = {"source": "the run's", "states": [int(t) for t in own]}
        else:
            chosen = {"source": "any state", "states": None}
        live = LiveScene(scene, grid)
        echo(_targets_line(chosen, own, any_target))
        recorder = DriveVideo(grid) if video else None
        options = {"actuation": actuation, "max_steps": max_steps or policy.config.max_steps,
                   "pos_tolerance": pos_tolerance, "yaw_tolerance": yaw_tolerance}
        levels = [drive_level(policy, live, grid, pairs, level, seed=seed, recorder=recorder, video=video, echo=echo,
                              **options) for level in drift]
        report = {"run": str(run), "scene": str(scene), "env": env, "env_name": names[env], "greedy": greedy,
                  "seed": seed, "targets": chosen, "run_targets": own,
                  "actuation": {"translation": actuation.translation,
                                "heading_deg": actuation.heading_deg, "bias_deg": actuation.bias_deg},
                  "pos_tolerance_m": pos_tolerance if pos_tolerance is not None else grid.grid_step_m / 2,
                  "yaw_tolerance_deg": yaw_tolerance, "turn_burst": TURN_BURST, "pinned": PINNED, "video_drives": video,
                  "levels": levels}
        plot = trajectory_plot(grid, levels)
        with output_folder(out), atomic_outputs(outputs) as temps:
            write_report(report, plot, *temps[:3])
            if recorder is not None:
                recorder.finish(temps[3])
    finally:
        if recorder is not None:
            recorder.close()
        if live is not None:
            live.close()
        grid.close()
    return report


def drive_level(policy, live: LiveScene, grid, pairs, level: float, *, actuation, seed: int, max_steps: int,
                pos_tolerance, yaw_tolerance: float, recorder=None, video: int = 0, echo=print) -> dict:
    """The drives of ``pairs`` (start, target) at drift ``level`` (every actuation error times
    it, the motion's random stream seeded by ``seed`` and the level), recorded by ``recorder``
    for the first ``video`` of them; their :func:`level_summary`."""
    moving = np.random.default_rng([seed, round(1000 * level)])
    every = max(1, len(pairs) // 10) if len(pairs) >= 50 else 0  # progress lines for long levels
    drives = []
    for i, (begin, goal) in enumerate(pairs):
        record = None
        if recorder is not None and i < video:
            recorder.begin(f"drift {level:g}, drive {i + 1}/{len(pairs)}")
            record = recorder
        drives.append(drive_episode(policy, live, grid, begin, goal, actuation=actuation.scaled(level), rng=moving,
                                    max_steps=max_steps, pos_tolerance=pos_tolerance, yaw_tolerance=yaw_tolerance,
                                    record=record))
        if every and (i + 1) % every == 0 and i + 1 < len(pairs):
            echo(f"drift {level:g}: {i + 1:,} of {len(pairs):,} drives")
    summary = level_summary(level, drives, grid.shortest_path[()])
    echo(f"drift {level:g}: {summary['success_pct']:.1f}% success, {summary['collisions']:.2f} collisions per "
         f"episode")
    return summary


def level_summary(level: float, drives, distances) -> dict:
    """One drift level of ``drive.json``: the means over its drives (success, length,
    collisions, SPL, final pose error, :func:`behaviour` counts, the pinned shares) and every
    drive with its poses."""
    shortest = [int(distances[e.start, e.target]) for e in drives]
    moved = [behaviour(e.actions, e.poses) for e in drives]
    failed = [m for m, e in zip(moved, drives) if not e.success]
    return {
        "drift": level, "episodes": len(drives),
        "success_pct": 100 * float(np.mean([e.success for e in drives])),
        "episode_length": float(np.mean([len(e.actions) for e in drives])),
        "collisions": float(np.mean([e.collisions for e in drives])),
        "spl": float(np.mean([e.success * d / max(len(e.actions), d) for e, d in zip(drives, shortest)])),
        "final_position_error_m": float(np.mean([e.position_error_m for e in drives])),
        "final_heading_error_deg": float(np.mean([e.heading_error_deg for e in drives])),
        **{key: float(np.mean([m[key] for m in moved])) for key in BEHAVIOURS},
        "pinned_pct": 100 * float(np.mean([m["longest_push"] >= PINNED for m in moved])),
        "failed_pinned_pct": 100 * float(np.mean([m["longest_push"] >= PINNED for m in failed])) if failed else None,
        "drives": [{"start": e.start, "target": e.target, "actions": e.actions, "collisions": e.collisions,
                    "success": e.success, "poses": np.round(np.array(e.poses), 4).tolist(),
                    "nominal": e.nominal, **m} for e, m in zip(drives, moved)],
    }


def _targets_line(chosen: dict, own, any_target: bool) -> str:
    """Which targets the drives go to, and why, for the console."""
    if chosen["source"] == "--target":
        return f"targets: state {chosen['states'][0]} (--target)"
    if chosen["source"] == "the run's":
        return (f"targets: the run's own for this environment ({', '.join(map(str, chosen['states']))}); "
                "--any-target for any state")
    if any_target and own is not None:
        return f"targets: any state (--any-target; the run was trained toward {', '.join(map(str, own))})"
    return "targets: any state (the run was trained on a random target every episode)"


def write_report(report: dict, plot: np.ndarray, json_path: Path, md_path: Path, png_path: Path):
    """drive.json (compact: every pose of every drive), drive.md (a row per drift level) and
    drive.png (:func:`trajectory_plot`)."""
    header = ["drift", "episodes", "success %", "avg. episode length", "collisions", "SPL", "final position error (m)",
              "final heading error (°)", "turns %", "turn bursts", "longest stride", "longest push", "pinned %",
              "failed drives pinned %"]
    cells = [[f"{r['drift']:g}", str(r["episodes"]), f"{r['success_pct']:.1f}", f"{r['episode_length']:.1f}",
              f"{r['collisions']:.2f}", f"{r['spl']:.3f}", f"{r['final_position_error_m']:.3f}",
              f"{r['final_heading_error_deg']:.1f}", f"{r['turns_pct']:.1f}", f"{r['turn_bursts']:.2f}",
              f"{r['longest_stride']:.1f}", f"{r['longest_push']:.1f}", f"{r['pinned_pct']:.0f}",
              "–" if r["failed_pinned_pct"] is None else format(r["failed_pinned_pct"], ".0f")]
             for r in report["levels"]]
    table = markdown(header, [dict(zip(header, row)) for row in cells])
    act = report["actuation"]
    note = (f"{report['run']} driving {report['scene']} ({report['env_name']}) live, "
            f"{'greedy' if report['greedy'] else 'sampled'} actions, seed {report['seed']}; actuation at drift 1: "
            f"step length ±{100 * act['translation']:g}% of α, heading ±{act['heading_deg']:g}° and "
            f"{act['bias_deg']:g}° drift per action (every term times the level). Turn bursts: "
            f"{report['turn_burst']} or more turns in a row, per drive; longest stride: forward steps in a row "
            f"that moved the robot; longest push: moves in a row that the scene blocked (means over drives); "
            f"pinned: a drive with {PINNED} or more blocked moves in a row.")
    json_path.write_text(json.dumps(report, separators=(",", ":")))
    md_path.write_text(note + "\n\n" + table + "\n![trajectories](drive.png)\n")
    png_path.write_bytes(look.png_bytes(plot, png_path, "the trajectory plot"))
