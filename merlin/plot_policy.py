"""``gridnav plot-policy``: where a trained policy sends the agent, as in the paper's Figure 3.

Over the top-down map of one grid file (axes in metres), each cell gets a grey arrow: the
policy's expected move from that cell toward the target, averaged over the cell's four
rotations (for rotation r, P(forward) along heading r minus P(backward)), drawn with its
length. In :mod:`gridnav.data.preview`'s visual language, shared with ``drive``: the target is a
magenta ring with a tick for its heading, the example episode from ``start`` (default: the
state farthest from the target) a path from a black dot, blue when it reaches the target and
red when not; a legend below says so.
Optionally the episode is written as an MP4 video, frame by frame: current view | target
view | map with the agent.
"""

import itertools
from pathlib import Path

import cv2
import numpy as np
import torch

from gridnav.data import preview as look  # the maps' visual language
from gridnav.data.dataset import GridFile
from gridnav.data.schema import BACKWARD, FORWARD, HEADINGS
from gridnav.env import GridNavEnv, resolve_device
from gridnav.errors import GridnavError
from gridnav.outputs import atomic_output

from .evaluate import load_run
from .models import images


def resolve_target(run, config, data, target: int | None = None, env_index: int | None = None):
    """(target, env_index, how the target was chosen) for drawing the run's policy on ``data``:
    the room label is the file's position in the run's training files (else 0) unless
    ``env_index`` is given; the target is ``target`` when given, else the run's own first
    fixed target for that environment; a run trained on random targets needs ``target``."""
    data = Path(data)
    if env_index is None:  # the room label: the file's position in the training data, else 0
        names = [Path(p).resolve() for p in config.data]
        env_index = names.index(data.resolve()) if data.resolve() in names else 0
    if not 0 <= env_index < len(config.data):
        raise GridnavError(f"--env-index {env_index}: the run {run} has {len(config.data)} environments "
                           f"(0..{len(config.data) - 1})")
    if target is not None:
        return int(target), env_index, f"target state {target} (--target)"
    own = config.env_targets(env_index)
    if not own:
        raise GridnavError(f"{run}: was trained on a random target every episode, so it has no target of its own "
                           f"for environment {env_index}; pass --target S, a state of {data}")
    more = f" (its targets there: {', '.join(map(str, own))})" if len(own) > 1 else ""
    return int(own[0]), env_index, f"target state {own[0]}, the run's own{more}"


def policy_map(run, data, target: int | None = None, *, start: int | None = None, greedy: bool = False,
               seed: int = 0, env_index: int | None = None, cell_px: int | None = None, device="cpu", loaded=None):
    """(map image BGR, trajectory states, video frames, reached) for ``target`` in the grid
    file ``data`` (:func:`resolve_target` when None). ``loaded``: :func:`load_run`'s result,
    when the caller has it."""
    config, model, _ = loaded or load_run(run)
    device = resolve_device(device)
    model.to(device)
    data = Path(data)
    target, env_index, _ = resolve_target(run, config, data, target, env_index)
    env = GridNavEnv([data], image_size=config.image_size, max_steps=config.max_steps,
                     rewards=config.rewards(shaped=False))
    grid = env.environments[0]
    n = len(grid.next_state)
    if not 0 <= target < n:
        raise GridnavError(f"{data}: --target must be a state in 0..{n - 1}, got {target}")
    room = torch.tensor([env_index], device=device)
    with GridFile(data) as f:
        cell, rotation = f.cell.astype(np.int64), f.rotation.astype(np.int64)
        px = cell_px or look.fitting_cell_px(cell, 480, smallest=12, largest=64)
        image = look.top_down_map(f, px)
        frame = look.MapFrame.of(f, px)
        pose = f.pose[()].astype(np.float64)
    centre = frame.cell_pixel

    # policies of every state toward the target (view 0 as the current view), as arrows
    with torch.no_grad():
        code = model.encode_target(images(grid.views[target, 0][None]).to(device))
    _draw_policy(image, model, grid, code, room, device, cell, rotation, centre, px)

    # one example episode
    distance = np.asarray(grid.shortest_path[:, target])
    if start is None:
        start = int(np.argmax(np.where(distance > 0, distance, -1)))
    if not 0 <= start < n or distance[start] <= 0:
        raise GridnavError(f"{data}: --start must be a state that can reach the target, got {start}")
    states, frames, terminated = _episode(env, model, code, room, device, target, start, seed, greedy)
    points = [centre(cell[s]) for s in states]
    colour = look.REACHED if terminated else look.MISSED
    for a, b in itertools.pairwise(points):
        cv2.line(image, a, b, colour, max(2, px // 10), cv2.LINE_AA)
    look.draw_start(image, points[0], max(3, px // 6))
    look.draw_target(image, centre(cell[target]), float(pose[target, 2]), max(4, px // 3))
    outcome = "reached" if terminated else "not reached"
    mapped = look.with_axes(image, frame)
    caption = (f"target state {target}; episode from state {start}: {len(states) - 1} actions, {outcome} "
               f"(shortest {int(distance[start])})")
    width = max(mapped.shape[1], 560)
    key = look.legend((("arrow", look.POLICY, "the policy's expected move from each cell"),
                       ("dot", look.START, "start"), ("ring", look.TARGET, "target (tick: heading)"),
                       ("line", look.REACHED, "episode, reached"), ("line", look.MISSED, "episode, not reached"),
                       *look.MAP_LEGEND), width)
    canvas = np.full((mapped.shape[0] + 30 + key.shape[0], width, 3), 255, np.uint8)
    canvas[30:30 + mapped.shape[0], :mapped.shape[1]] = mapped
    canvas[30 + mapped.shape[0]:] = key
    cv2.putText(canvas, caption, (6, 20), look.FONT, 0.45, look.TEXT, 1, cv2.LINE_AA)
    video = [_frame(current, target_view, image, centre(cell[s]), px)
             for (current, target_view), s in zip(frames, states)]
    return canvas, states, video, bool(terminated)


def cell_moves(model, grid, code, room, device, cell, rotation) -> list[tuple[tuple, np.ndarray]]:
    """(cell, expected move) of every cell toward the target (``code``): for each of the
    cell's headings r, P(forward) along heading r minus P(backward), averaged; in cells."""
    n = len(grid.next_state)
    with torch.no_grad():
        probabilities = torch.cat([model(images(grid.views[s:s + 64, 0]).to(device), target_code=code,
                                         env_index=room.expand(len(grid.views[s:s + 64])))["policy"]
                                   for s in range(0, n, 64)]).cpu().numpy()
    move = (probabilities[:, FORWARD, None] - probabilities[:, BACKWARD, None]) * HEADINGS[rotation]
    return [(tuple(c), move[np.flatnonzero((cell == c).all(axis=1))].mean(axis=0)) for c in np.unique(cell, axis=0)]


def _draw_policy(image, model, grid, code, room, device, cell, rotation, centre, px):
    """An arrow from each cell of ``image``: the policy's expected move there toward the
    target (:func:`cell_moves`), where it is longer than 5% of a cell."""
    for c, vector in cell_moves(model, grid, code, room, device, cell, rotation):
        (u, v) = centre(c)
        tip = (int(u + vector[0] * px * 0.9), int(v - vector[1] * px * 0.9))
        if np.hypot(*vector) > 0.05:
            cv2.arrowedLine(image, (u, v), tip, look.POLICY, max(1, px // 14), cv2.LINE_AA, tipLength=0.35)


def _episode(env, model, code, room, device, target: int, start: int, seed: int, greedy: bool):
    """(states, (current, target) view pairs, reached) of one episode from ``start``, actions
    sampled with a generator seeded by ``seed`` (or the most likely with ``greedy``)."""
    obs, info = env.reset(seed=seed, options={"env_index": 0, "target": target, "start": start})
    states, frames = [start], []
    rng = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        while True:
            frames.append((obs["current"], obs["target"]))
            policy = model(images(obs["current"][None]).to(device), env_index=room, target_code=code)["policy"][0].cpu()
            action = int(policy.argmax()) if greedy else int(torch.multinomial(policy, 1, generator=rng))
            obs, _, terminated, truncated, info = env.step(action)
            states.append(info["state"])
            if terminated or truncated:
                frames.append((obs["current"], obs["target"]))
                return states, frames, terminated


def _frame(current, target, image, agent, px):
    """current view | target view | map with the agent, as one BGR frame."""
    h = image.shape[0]
    views = [cv2.resize(cv2.cvtColor(v, cv2.COLOR_RGB2BGR), (h, h), interpolation=cv2.INTER_NEAREST)
             for v in (current, target)]
    board = image.copy()
    cv2.circle(board, agent, max(4, px // 4), (0, 200, 255), -1)
    frame = np.hstack(views + [board])
    return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]  # even sizes for the codec


def write_outputs(image, video, out: Path, video_path: Path | None, fps: int = 4):
    """The PNG and, if asked, the MP4, each written atomically."""
    data = look.png_bytes(image, out, "the plot")
    with atomic_output(out) as tmp:
        tmp.write_bytes(data)
    if video_path is not None:
        with atomic_output(video_path) as tmp:
            path = tmp.with_suffix(".mp4")
            height, width = video[0].shape[:2]
            writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
            if not writer.isOpened():
                raise GridnavError(f"{video_path}: OpenCV cannot write MP4 video here (no mp4v encoder)")
            for frame in video:
                writer.write(frame)
            writer.release()
            path.replace(tmp)
