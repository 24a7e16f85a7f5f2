"""Imitation pretraining (``pretrain_samples``, not in the paper): before any environment
step, the network learns the shortest paths' next actions by supervised learning.

Each batch draws ``PRETRAIN_BATCH`` (room, start, target) triples as an episode's reset
does (a room uniformly, a target among its targets, a start that can reach it; or, with
``pretrain_rooms = "pairs"``, a room in proportion to its reachable (start, target) pairs,
so that the kitchen's 226,000 pairs are not drawn as often as the tiny bathroom's 15,000), shows the
start's view at random among its valid views and the target's view 0, and asks the policy
for the next-best actions: the loss is −log of the probability π gives the actions on some
shortest path (:func:`merlin.models.action_loss`), the batch mean, with its own Adam at
``pretrain_lr`` (constant, or with ``pretrain_schedule = "cosine"`` decayed to 0 over the
pretraining's samples; not the run's optimiser, whose statistics start at the first RL update).
With ``pretrain_share`` k > 1 each drawn start view is paired with k targets and each target
with k starts (:func:`pair_sampler`), so that the extractor, half of a pair's FLOPs, runs on
about 2B / k views a batch instead of 2B. With ``pretrain_localise`` w > 0 a linear head on
the extractor's output (discarded afterwards) learns which state each view shows, w times its
cross-entropy added to the loss: a dense localisation signal for the CNN. It
is an oracle, as ``imitation`` and ``aux_actions`` are: the shortest paths are the file's.
No value, room or auxiliary loss is trained here. ``tools/imitation_bound.py`` runs the
same loop alone to measure how fast the network can learn the task given the answers.
"""

import time
from typing import NamedTuple

import numpy as np
import torch

from gridnav.env.environments import optimal_actions

from .models import action_loss, images

#: Pairs per pretraining update (the batch the bound was measured with).
PRETRAIN_BATCH = 256
#: What a run's pretraining did (samples, updates, seconds, last loss), in its run folder.
PRETRAIN = "pretrain.json"


def room_shares(environments, rooms: str = "uniform") -> np.ndarray:
    """The probability of each room in a drawn pair: uniform, or in proportion to its
    reachable (start, target) pairs (``pairs``)."""
    if rooms == "uniform":
        return np.full(len(environments), 1 / len(environments))
    if rooms != "pairs":
        raise ValueError(f"rooms must be uniform or pairs, got {rooms!r}")
    pairs = np.array([(e.shortest_path[:, e.targets] > 0).sum() for e in environments], dtype=float)
    return pairs / pairs.sum()


def cosine_lr(lr: float, seen: int, samples: int) -> float:
    """The learning rate after ``seen`` of ``samples`` pairs under the cosine schedule."""
    return lr * 0.5 * (1 + np.cos(np.pi * min(seen / samples, 1.0)))


class Pairs(NamedTuple):
    """A drawn batch: the distinct views it shows (N, S, S, 3) uint8, each pair's current and
    target view as rows of them (B,), its next-best actions (B, 4) bool, its room (B,), and the
    state each view shows (N,), numbered across the rooms (room r's states after rooms < r's)."""
    views: np.ndarray
    current: np.ndarray
    target: np.ndarray
    optimal: np.ndarray
    rooms: np.ndarray
    states: np.ndarray


def schedule_lr(optimizer, schedule: str, lr: float, seen: int, samples: int) -> None:
    """Set the optimiser's learning rate for the next update: ``lr`` (constant) or
    :func:`cosine_lr` after ``seen`` of ``samples`` pairs."""
    if schedule == "cosine":
        for group in optimizer.param_groups:
            group["lr"] = cosine_lr(lr, seen, samples)


def pair_sampler(environments, batch: int, rng, rooms: str = "uniform", share: int = 1):
    """A function drawing one batch of ``batch`` pairs (:class:`Pairs`), as an episode's reset
    draws them (``rooms``: how a pair's room is drawn, :func:`room_shares`).

    ``share`` k > 1: a room's pairs come from about count / k starts (a state at random among
    those that reach a target, a valid view of it) and as many targets, each start paired with
    k of the targets and each target with k starts (pairs where the start cannot reach the
    target or is it are left out, so a batch can fall a few pairs short of ``batch``); the
    extractor then sees about 2B / k views, not 2B."""
    # The k-th start that can reach target t is the first s with starts[s, t] > k (cumulative
    # counts), the k-th valid view of s the first v with views[s, v] > k: a whole batch's
    # choices at once, each uniform as rng.choice over the candidates would be.
    starts = [np.cumsum(e.shortest_path > 0, axis=0, dtype=np.int32) for e in environments]  # s reaches t, s != t
    views = [np.cumsum(e.valid, axis=1, dtype=np.int32) for e in environments]
    reaching = [np.flatnonzero((e.shortest_path[:, e.targets] > 0).any(axis=1)) for e in environments]
    shares = None if rooms == "uniform" else room_shares(environments, rooms)
    first = np.cumsum([0] + [len(e.views) for e in environments])  # room r's states are first[r] ...

    def valid_view(r, start):
        row = views[r][start]                                              # (count, V)
        return (row > (rng.random(len(start)) * row[:, -1]).astype(np.int32)[:, None]).argmax(axis=1)

    def draw() -> Pairs:
        rooms = np.sort(rng.integers(len(environments), size=batch) if shares is None  # the draws of runs before
                        else rng.choice(len(environments), size=batch, p=shares))
        shown, current, target, optimal, room, states = [], [], [], [], [], []
        offset = 0
        for r in np.unique(rooms):
            e, count = environments[r], int((rooms == r).sum())
            if share == 1:
                goals = e.targets[rng.integers(len(e.targets), size=count)]  # each reachable (load_environments)
                column = starts[r][:, goals]                                   # (n, count)
                start = (column > (rng.random(count) * column[-1]).astype(np.int32)).argmax(axis=0)
                i = j = np.arange(count)
            else:
                m = max(-(-count // share), min(count, share))
                goals = e.targets[rng.integers(len(e.targets), size=m)]
                start = reaching[r][rng.integers(len(reaching[r]), size=m)]
                partners = min(share, m)
                i = np.repeat(np.arange(m), partners)
                j = (i + np.tile(np.arange(partners), m)) % m                  # start i with targets i .. i + k - 1
                keep = e.shortest_path[start[i], goals[j]] > 0
                i, j = i[keep][:count], j[keep][:count]
            shown += [e.views[start, valid_view(r, start)], e.views[goals, 0]]
            current.append(offset + i)
            target.append(offset + len(start) + j)
            optimal.append(optimal_actions(e, start[i], goals[j]))
            room.append(np.full(len(i), r))
            states += [first[r] + start, first[r] + goals]
            offset += len(start) + len(goals)
        return Pairs(np.concatenate(shown), np.concatenate(current), np.concatenate(target), np.concatenate(optimal),
                     np.concatenate(room), np.concatenate(states))

    return draw


def localiser(model, environments) -> torch.nn.Linear:
    """``pretrain_localise``'s head: which state (of all the rooms') a view shows, from the
    extractor's output; used by the pretraining only, not kept in the model."""
    return torch.nn.Linear(model.extractor.feature_dim, sum(len(e.views) for e in environments)).to(
        next(model.parameters()).device)


def imitation_optimizer(model, lr: float, extra=None):
    """Adam over the model's parameters (and ``extra``'s), fused (one kernel over them all: 3.7
    against 36 ms a step for MERLIN's 3.9M parameters on one thread here, when written)."""
    parameters = list(model.parameters()) + (list(extra.parameters()) if extra is not None else [])
    return torch.optim.Adam(parameters, lr=lr, fused=True)


def imitation_step(model, optimizer, draw, device, localise: float = 0.0, head=None) -> tuple[float, int]:
    """One supervised update on a drawn batch: (its next-best-action loss, its size). The
    extractor runs once over the batch's distinct views; the pairs read their rows. With
    ``localise`` w > 0, w times the cross-entropy of ``head`` (:func:`localiser`) naming each
    view's state is added to the loss."""
    pairs = draw()
    codes = model.extractor(images(pairs.views).to(device))
    current, target = (torch.from_numpy(a).to(device) for a in (pairs.current, pairs.target))
    out = model(codes[current], codes[target], act_only=True, extracted=True)
    loss = action_loss(out["policy"].clamp_min(1e-8).log(), torch.from_numpy(pairs.optimal).to(device)).mean()
    total = loss
    if localise > 0:
        total = loss + localise * torch.nn.functional.cross_entropy(
            head(codes), torch.from_numpy(pairs.states).to(device))
    optimizer.zero_grad()
    total.backward()
    optimizer.step()
    return loss.item(), len(pairs.current)


def pretrain(model, environments, samples: int, lr: float, seed: int, device="cpu", echo=print,
             report_every: int = 100_000, rooms: str = "uniform", schedule: str = "constant", share: int = 1,
             localise: float = 0.0) -> dict:
    """Imitation pretraining of ``model`` (in place) on ``samples`` pairs; what it did:
    samples, updates, seconds, the last loss."""
    head = localiser(model, environments) if localise > 0 else None
    optimizer = imitation_optimizer(model, lr, head)
    draw = pair_sampler(environments, PRETRAIN_BATCH, np.random.default_rng(seed + 7_777), rooms, share)
    started, seen, updates, loss = time.perf_counter(), 0, 0, float("nan")
    model.train()
    while seen < samples:
        schedule_lr(optimizer, schedule, lr, seen, samples)
        loss, size = imitation_step(model, optimizer, draw, device, localise, head)
        seen, updates = seen + size, updates + 1
        if seen // report_every > (seen - size) // report_every or seen >= samples:
            echo(f"pretraining: {seen:,} of {samples:,} pairs, {updates:,} updates, "
                 f"{time.perf_counter() - started:.0f} s, loss {loss:.3f}")
    return {"samples": seen, "updates": updates, "seconds": round(time.perf_counter() - started, 1),
            "loss": round(loss, 4), "lr": lr, "batch": PRETRAIN_BATCH, "rooms": rooms, "schedule": schedule,
            "share": share, "localise": localise}
