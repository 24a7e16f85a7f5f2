"""Imitation pretraining (``pretrain_samples``, not in the paper): before any environment
step, the network learns the shortest paths' next actions by supervised learning.

Each batch draws ``PRETRAIN_BATCH`` (room, start, target) triples as an episode's reset
does (a room uniformly, a target among its targets, a start that can reach it), shows the
start's view at random among its valid views and the target's view 0, and asks the policy
for the next-best actions: the loss is −log of the probability π gives the actions on some
shortest path (:func:`merlin.models.action_loss`), the batch mean, with its own Adam at
``pretrain_lr`` (not the run's optimiser, whose statistics start at the first RL update). It
is an oracle, as ``imitation`` and ``aux_actions`` are: the shortest paths are the file's.
No value, room or auxiliary loss is trained here. ``tools/imitation_bound.py`` runs the
same loop alone to measure how fast the network can learn the task given the answers.
"""

import time

import numpy as np
import torch

from gridnav.env.environments import optimal_actions

from .models import action_loss, images

#: Pairs per pretraining update (the batch the bound was measured with).
PRETRAIN_BATCH = 256
#: What a run's pretraining did (samples, updates, seconds, last loss), in its run folder.
PRETRAIN = "pretrain.json"


def pair_sampler(environments, batch: int, rng):
    """A function drawing one batch: (current, target) uint8 views (B, S, S, 3), the next-best
    actions (B, 4) bool and the rooms (B,), as an episode's reset draws them."""
    valid = [[np.flatnonzero(row) for row in e.valid] for e in environments]
    reach = [e.shortest_path > 0 for e in environments]  # reach[s, t]: s can reach t and is not t

    def draw():
        rooms = np.sort(rng.integers(len(environments), size=batch))
        current, target, optimal = [], [], []
        for r in np.unique(rooms):
            e, count = environments[r], int((rooms == r).sum())
            goals = e.targets[rng.integers(len(e.targets), size=count)]  # each reachable (load_environments)
            starts = np.array([rng.choice(np.flatnonzero(reach[r][:, g])) for g in goals])
            views = np.array([rng.choice(valid[r][s]) for s in starts])
            current.append(e.views[starts, views])
            target.append(e.views[goals, 0])
            optimal.append(optimal_actions(e, starts, goals))
        return np.concatenate(current), np.concatenate(target), np.concatenate(optimal), rooms

    return draw


def imitation_step(model, optimizer, draw, device) -> tuple[float, int]:
    """One supervised update on a drawn batch: (its loss, its size)."""
    current, target, optimal, _ = draw()
    out = model(images(current).to(device), images(target).to(device), act_only=True)
    loss = action_loss(out["policy"].clamp_min(1e-8).log(), torch.from_numpy(optimal).to(device)).mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item(), len(current)


def pretrain(model, environments, samples: int, lr: float, seed: int, device="cpu", echo=print,
             report_every: int = 100_000) -> dict:
    """Imitation pretraining of ``model`` (in place) on ``samples`` pairs; what it did:
    samples, updates, seconds, the last loss."""
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    draw = pair_sampler(environments, PRETRAIN_BATCH, np.random.default_rng(seed + 7_777))
    started, seen, updates, loss = time.perf_counter(), 0, 0, float("nan")
    model.train()
    while seen < samples:
        loss, size = imitation_step(model, optimizer, draw, device)
        seen, updates = seen + size, updates + 1
        if seen // report_every > (seen - size) // report_every or seen >= samples:
            echo(f"pretraining: {seen:,} of {samples:,} pairs, {updates:,} updates, "
                 f"{time.perf_counter() - started:.0f} s, loss {loss:.3f}")
    return {"samples": seen, "updates": updates, "seconds": round(time.perf_counter() - started, 1),
            "loss": round(loss, 4), "lr": lr, "batch": PRETRAIN_BATCH}
