"""How alike the views of different states are, per room: the views a policy cannot tell apart
by their pixels alone.

    python tools/view_aliasing.py [--data runs/bench_train_data] [--image-size 48]
                                  [--out results/learners/view-aliasing.md]

For each grid file (the four rooms as ``tools/bench_train.py`` renders them, by default) at
the network's input size (each view resized as the environments resize it), with the mean
squared difference of two views' pixels (0–1) as their distance:

- **target views** (view 0 of each state, what an episode shows as the target): how many have
  another state's view 0 at distance 0 (the same pixels), below 1e-4 (about 1% per pixel) and
  below 1e-3 (about 3%): targets that a policy reading pixels tells from another state's only
  by differences that small; and for the targets below 1e-3 (look-alike targets), the median
  number of other states whose view 0 is that close (their look-alikes) and the median
  number of actions from the target to its nearest look-alike (the file's shortest paths);
- **current views** (every valid view): how many have their nearest view (among all valid
  views of the room) in another state rather than among the other views of their own state;
- the mean shortest path between two states that reach each other, from the file's graph.

A descriptive measure of the data, not of a network: a CNN can separate views closer than
these thresholds, at the cost of fitting them. Writes ``--out`` (Markdown) and the same
figures as JSON beside it.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

#: Distances (mean squared pixel difference, 0-1) below which two target views are counted alike.
THRESHOLDS = (1e-4, 1e-3)


def distances(a, b):
    """Mean squared difference between every row of ``a`` and every row of ``b`` (float32, 0-1)."""
    import torch

    a, b = torch.from_numpy(a), torch.from_numpy(b)
    return (torch.cdist(a, b) ** 2 / a.shape[1]).numpy()


def target_distances(environment) -> np.ndarray:
    """(n, n) distances between the states' target views (view 0), the diagonal inf."""
    n = len(environment.views)
    flat = environment.views[:, 0].reshape(n, -1).astype(np.float32) / 255
    targets = distances(flat, flat)
    np.fill_diagonal(targets, np.inf)
    return targets


def room_aliasing(environment) -> dict:
    """The counts of the module's docstring for one :class:`gridnav.env.Environment`."""
    n, k = environment.valid.shape
    flat = environment.views.reshape(n, k, -1).astype(np.float32) / 255
    targets = target_distances(environment)
    nearest = targets.min(1)
    alike = np.flatnonzero(nearest < THRESHOLDS[1])
    counts = [int((targets[t] < THRESHOLDS[1]).sum()) for t in alike]
    actions = [int(environment.shortest_path[t, targets[t] < THRESHOLDS[1]].min()) for t in alike]
    valid = environment.valid.reshape(-1)
    views, states = flat.reshape(n * k, -1)[valid], np.repeat(np.arange(n), k)[valid]
    between = distances(views, views)
    np.fill_diagonal(between, np.inf)
    same = states[:, None] == states[None, :]
    other_state = np.where(same, np.inf, between).min(1)
    own_state = np.where(same, between, np.inf).min(1)
    return {"room": environment.name, "states": int(n), "valid_views": int(valid.sum()),
            "targets_identical": int((nearest == 0).sum()),
            **{f"targets_below_{t:g}": int((nearest < t).sum()) for t in THRESHOLDS},
            "target_nearest_median": float(np.median(nearest)),
            "look_alikes_median": float(np.median(counts)) if counts else None,
            "look_alike_actions_median": float(np.median(actions)) if actions else None,
            "views_nearest_elsewhere": int((other_state < own_state).sum()),
            "mean_shortest_path": float(environment.shortest_path[environment.shortest_path > 0].mean())}


def write(out: Path, rooms: list[dict], image_size: int, files) -> str:
    lines = ["# How alike the views of different states are", "",
             f"Written by `python tools/view_aliasing.py --image-size {image_size}` on "
             + ", ".join(f"`{Path(f).name}`" for f in files)
             + ": distances are the mean squared difference of two views' pixels (0–1) at "
             f"{image_size}x{image_size}.", "",
             "| room | states | target views with another state's view 0 identical | below 1e-4 | below 1e-3 "
             "| median distance to the nearest other target view | below 1e-3: median look-alikes each "
             "| below 1e-3: median actions to the nearest look-alike | valid views | views nearest to another state's "
             "view | mean shortest path between two states (actions) |", "|" + " --- |" * 11]

    def median(value):
        return "–" if value is None else f"{value:g}"

    for r in rooms:
        elsewhere = f"{r['views_nearest_elsewhere']} ({100 * r['views_nearest_elsewhere'] / r['valid_views']:.1f}%)"
        lines.append(f"| {r['room']} | {r['states']} | {r['targets_identical']} | {r['targets_below_0.0001']} | "
                     f"{r['targets_below_0.001']} | {r['target_nearest_median']:.4f} | "
                     f"{median(r['look_alikes_median'])} | {median(r['look_alike_actions_median'])} | "
                     f"{r['valid_views']} | {elsewhere} | {r['mean_shortest_path']:.1f} |")
    text = "\n".join(lines) + "\n"
    from gridnav.outputs import atomic_output

    with atomic_output(out) as tmp:
        tmp.write_text(text)
    with atomic_output(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps({"image_size": image_size, "files": [Path(f).name for f in files],
                                   "rooms": rooms}, indent=1) + "\n")
    return text


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    parser.add_argument("--image-size", type=int, default=48)
    parser.add_argument("--out", type=Path, default=ROOT / "results" / "learners" / "view-aliasing.md")
    args = parser.parse_args()
    from bench_train import four_rooms

    from gridnav.env import load_environments

    files = four_rooms(args.data, echo=lambda *_: None)
    rooms = [room_aliasing(e) for e in load_environments(files, args.image_size)]
    print(write(args.out, rooms, args.image_size, files))


if __name__ == "__main__":
    main()
