"""The learner core both training engines share (the A3C workers of :mod:`merlin.a3c` and
the synchronous learner of :mod:`merlin.sync`): n-step returns, the actor-critic loss of a
rollout batch, the learning-rate schedule, one optimiser update (:func:`apply_update`), the
per-environment sums of the loss terms that the metrics report (:class:`LossSums`) and the
record of a finished episode (:func:`episode_record`)."""

import math

import numpy as np
import torch

from gridnav.errors import GridnavError, one_line

from .checkpoint import CHECKPOINT
from .config import TrainConfig
from .models import action_loss, room_loss


def n_step_returns(rewards, terminated, truncated, bootstrap, truncated_value, gamma: float):
    """n-step returns of a (T, M) rollout of M environments that reset when an episode ends.

    R_t = r_t                    where the episode terminated at step t (reached the target)
    R_t = r_t + γ·V(s_end)       where it was truncated at step t (``truncated_value[t]``)
    R_t = r_t + γ·R_{t+1}        otherwise, with R_T = ``bootstrap`` = V(s_T)

    Tensors (on any device) give a tensor, as the synchronous learner uses it; arrays give a
    float64 array, as A3C's workers do.
    """
    if torch.is_tensor(rewards):
        returns = torch.empty_like(rewards)
        running = bootstrap.clone()
        for t in range(len(rewards) - 1, -1, -1):
            running = rewards[t] + gamma * torch.where(truncated[t], truncated_value[t], running)
            running = torch.where(terminated[t], rewards[t], running)
            returns[t] = running
        return returns
    as_tensor = [torch.as_tensor(np.asarray(a, dtype=np.float64 if i in (0, 3, 4) else bool))
                 for i, a in enumerate((rewards, terminated, truncated, bootstrap, truncated_value))]
    return n_step_returns(*as_tensor, gamma).numpy()


def actor_critic_loss(model, config: TrainConfig, current, target, actions, rooms, returns, optimal=None,
                      target_index=None):
    """(loss, per-sample terms) of one rollout batch of B samples, as both engines learn from it
    (A3C's workers and the synchronous A2C learner; ``a3c_loss`` is its former name).

    current, target : (B, 3, S, S) images; actions, rooms : (B,) int64; returns : (B,) the
    n-step returns; optimal : (B, 4) bool, the next-best actions (needed with ``aux_actions``).
    With ``target_index`` (B,) int64, ``target`` holds each distinct target image once (an
    episode's target is the same at every step) and sample i's is ``target[target_index[i]]``:
    the target branch is then computed once per episode, not once per sample, with the same
    loss and gradients (a gather's backward sums the repeated uses).
    Per sample: −log π(a)·A + value_weight·½A² − entropy·H(π), with the advantage A = R − V
    detached in the policy term, + room_weight·L_rc for MERLIN, + aux_actions·L_act when
    that option is on, + imitation·(−log of the policy's probability of the next-best actions)
    when that one is; summed over the samples, or their mean with ``loss_reduction =
    "mean"``. The RL terms use only the policy and the value, so they never reach the room
    classifier or the action predictor; L_rc uses only the room logits, L_act only the
    predicted action logits.
    """
    out = _forward(model, current, target, rooms, target_index)
    policy = out["policy"].clamp_min(1e-8)
    log_prob = policy.log().gather(1, actions.reshape(-1, 1)).squeeze(1)
    advantage = returns - out["value"]
    terms = {"policy_loss": -(log_prob * advantage.detach()), "value_loss": 0.5 * advantage.pow(2),
             "entropy": -(policy * policy.log()).sum(1)}
    return _total(out, config, terms, rooms, optimal)


def _forward(model, current, target, rooms, target_index):
    if target_index is None:
        return model(current, target, env_index=rooms)
    return model(current, env_index=rooms, target_code=model.encode_target(target)[target_index])


def _total(out, config: TrainConfig, terms: dict, rooms, optimal):
    """(loss, terms): the RL terms weighted, the room classifier's and the action predictor's
    losses added where the model has them, reduced over the batch."""
    per_sample = terms["policy_loss"] + config.value_weight * terms["value_loss"] - config.entropy * terms["entropy"]
    if "room_logits" in out:
        rc = room_loss(out["room_logits"], rooms, config.room_loss, reduce=False)
        per_sample = per_sample + config.room_weight * rc
        terms["rc_loss"] = rc
        terms["rc_correct"] = (out["room_logits"].argmax(1) == rooms).float()
    if "action_logits" in out:
        if optimal is None:
            raise ValueError("a model with an action predictor needs the next-best actions (optimal)")
        act = action_loss(out["action_logits"], optimal)
        per_sample = per_sample + config.aux_actions * act
        terms["action_loss"] = act
    if "gate_log_weights" in out:  # gate supervised: expert i for room i
        gate = -out["gate_log_weights"].gather(1, rooms.unsqueeze(1)).squeeze(1)
        per_sample = per_sample + config.gate_weight * gate
        terms["gate_loss"] = gate
    if config.imitation > 0:
        if optimal is None:
            raise ValueError("imitation needs the next-best actions (optimal)")
        imitation = action_loss(out["policy"].clamp_min(1e-8).log(), optimal)
        per_sample = per_sample + config.imitation * imitation
        terms["imitation_loss"] = imitation
    loss = per_sample.mean() if config.loss_reduction == "mean" else per_sample.sum()
    return loss, terms


def ppo_loss(model, config: TrainConfig, current, target, actions, rooms, returns, advantages, old_log_prob,
             optimal=None, target_index=None):
    """(loss, per-sample terms) of one PPO minibatch (Schulman et al. 2017): the clipped
    surrogate −min(ρ·A, clip(ρ, 1 − ε, 1 + ε)·A) with ρ = π(a)/π_old(a) (``old_log_prob``: log
    π_old(a), from acting) and ε = ``ppo_clip``, + value_weight·½(R − V)², − entropy·H(π), and
    the room-classifier and next-best-action terms exactly as :func:`actor_critic_loss`.
    ``advantages``: A (from :func:`gae`, normalised by the caller); ``returns``: R = A + V_old
    before normalising. The other arguments as :func:`actor_critic_loss`'s."""
    out = _forward(model, current, target, rooms, target_index)
    policy = out["policy"].clamp_min(1e-8)
    ratio = (policy.log().gather(1, actions.reshape(-1, 1)).squeeze(1) - old_log_prob).exp()
    clipped = ratio.clamp(1 - config.ppo_clip, 1 + config.ppo_clip)
    terms = {"policy_loss": -torch.minimum(ratio * advantages, clipped * advantages),
             "value_loss": 0.5 * (returns - out["value"]).pow(2), "entropy": -(policy * policy.log()).sum(1)}
    return _total(out, config, terms, rooms, optimal)


def gae(rewards, values, terminated, truncated, truncated_value, bootstrap, gamma: float, lam: float):
    """Generalised advantage estimates (Schulman et al. 2016) of a (T, M) rollout of M
    environments that reset when an episode ends, as tensors: δ_t = r_t + γ·V' − V(s_t) with
    V' = 0 where the episode terminated at step t, V(s_end) (``truncated_value``) where it was
    truncated, V(s_{t+1}) otherwise (``bootstrap`` after the last step); A_t = δ_t +
    γλ·A_{t+1} within an episode. With λ = 1, A + V are :func:`n_step_returns`."""
    advantages = torch.empty_like(rewards)
    running = torch.zeros_like(bootstrap)
    next_value = bootstrap
    for t in range(len(rewards) - 1, -1, -1):
        ended = terminated[t] | truncated[t]
        after = torch.where(terminated[t], torch.zeros_like(next_value),
                            torch.where(truncated[t], truncated_value[t], next_value))
        delta = rewards[t] + gamma * after - values[t]
        running = delta + gamma * lam * torch.where(ended, torch.zeros_like(running), running)
        advantages[t] = running
        next_value = values[t]
    return advantages


def curriculum_limits(config: TrainConfig, step: int, farthest) -> list[int] | None:
    """The start-target distance curriculum (``curriculum_steps``) at env step ``step``: per
    environment, the farthest a new training episode may start from its target, in actions
    (``farthest``: each environment's largest start-target distance), growing linearly from 1
    to ``farthest``; None once it is over, or without one."""
    if not config.curriculum_steps or step >= config.curriculum_steps:
        return None
    share = step / config.curriculum_steps
    return [max(1, math.ceil(share * int(f))) for f in farthest]


def farthest_distances(environments) -> list[int]:
    """Each environment's largest finite start-target distance (curriculum_limits' ``farthest``)."""
    return [int(e.shortest_path.max()) for e in environments]


def learning_rate(config: TrainConfig, step: int) -> float:
    """The learning rate at env step ``step``: ``linear`` decays it to 0 at ``config.steps``
    (so a convergence step depends on the budget given), ``constant`` keeps ``config.lr``."""
    if config.lr_schedule == "constant":
        return config.lr
    return config.lr * max(0.0, 1.0 - step / config.steps)


# ---------------------------------------------------------------- the optimiser

class _SharedStatistics:
    """Optimiser state created at once and moved to shared memory, for all workers to update."""

    def init_shared_state(self):
        for group in self.param_groups:
            for p in group["params"]:
                state = self.state[p]
                if not state:  # a fused kernel reads its step count where the parameters are
                    state["step"] = torch.zeros((), device=p.device if group.get("fused") else "cpu")
                    for name in self._buffers:
                        state[name] = torch.zeros_like(p.data)
        self.share_memory()

    def share_memory(self):
        for group in self.param_groups:
            for p in group["params"]:
                for value in self.state[p].values():
                    if torch.is_tensor(value):
                        value.share_memory_()


class SharedRMSprop(_SharedStatistics, torch.optim.RMSprop):
    _buffers = ("square_avg",)


class SharedAdam(_SharedStatistics, torch.optim.Adam):
    _buffers = ("exp_avg", "exp_avg_sq")


def build_optimizer(config: TrainConfig, model):
    """The shared optimiser of ``config``, its statistics in shared memory. Its kernels, by
    ``python tools/bench_kernels.py`` (one thread, MERLIN's 3.9M parameters): Adam's fused
    one (4.1 against 24.9 ms a step with ``foreach``); RMSprop's per-parameter loop on the CPU
    (8.3 against 22.4 ms with ``foreach``), ``foreach`` on a GPU, where launches cost more."""
    if config.optimizer == "adam":
        optimizer = SharedAdam(model.parameters(), lr=config.lr, fused=True)
    else:
        cuda = next(model.parameters()).device.type == "cuda"
        optimizer = SharedRMSprop(model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha, eps=config.rmsprop_eps,
                                  foreach=cuda)
    optimizer.init_shared_state()
    return optimizer


def restore_optimizer(optimizer, state: dict, path=CHECKPOINT):
    """Load saved optimiser statistics and put them back in shared memory."""
    params = sum(len(group["params"]) for group in optimizer.param_groups)
    if len(state.get("state", {})) != params:
        raise GridnavError(f"{path}: the saved optimiser state holds statistics for {len(state.get('state', {}))} "
                           f"of the model's {params} parameters; the checkpoint is damaged")
    try:
        optimizer.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError, TypeError) as error:
        raise GridnavError(f"{path}: the saved optimiser state does not fit the model "
                           f"({one_line(error)[:200]})") from None
    optimizer.share_memory()


# ---------------------------------------------------------------- one update

#: the former name of :func:`actor_critic_loss`, from when only A3C's workers used it
a3c_loss = actor_critic_loss


def apply_update(model, optimizer, config: TrainConfig, loss, step: int, lr_scale: float = 1.0,
                 reduce_gradients=None) -> float:
    """One optimiser update from ``loss``: the gradients (then ``reduce_gradients()``, the
    all-reduce of several ranks, where given), the norm clipped to ``config.grad_clip``, the
    learning rate of env step ``step`` times ``lr_scale`` (the finishing phase's factor), the
    step. The optimiser's statistics may be shared (A3C's hogwild workers). Returns the
    learning rate used."""
    optimizer.zero_grad(set_to_none=False)
    loss.backward()
    if reduce_gradients is not None:
        reduce_gradients()
    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
    lr = learning_rate(config, step) * lr_scale
    for group in optimizer.param_groups:
        group["lr"] = lr
    optimizer.step()
    return lr


class LossSums:
    """Per-environment sums of the loss terms over an engine's recent updates, reported as
    the metrics' ``losses`` rows every :attr:`EVERY` updates (then started afresh)."""

    EVERY = 20
    NAMES = ("policy_loss", "value_loss", "entropy", "rc_loss", "rc_correct", "action_loss", "imitation_loss",
             "gate_loss", "samples")

    def __init__(self, n_envs: int):
        self.n_envs = n_envs
        self.sums = {name: np.zeros(n_envs) for name in self.NAMES}
        self.updates = 0

    def add(self, rooms, terms: dict):
        """One update's per-sample ``terms`` (tensors, on any device) of the samples' ``rooms``."""
        rooms = torch.as_tensor(rooms).reshape(-1)
        for name, values in terms.items():
            self.sums[name] += torch.bincount(rooms, weights=values.detach().double(),
                                              minlength=self.n_envs).cpu().numpy()
        self.sums["samples"] += torch.bincount(rooms, minlength=self.n_envs).cpu().numpy()
        self.updates += 1

    @property
    def due(self) -> bool:
        return self.updates >= self.EVERY

    def total(self, parts):
        """Take the sums of all ranks (``parts``: every rank's :attr:`sums`, this one's included)."""
        self.sums = {name: sum(part[name] for part in parts) for name in self.NAMES}

    def reports(self, lr: float) -> list[tuple]:
        """The ("losses", room, sums) reports of every environment with samples, the sums then reset."""
        out = [("losses", int(e), {name: float(self.sums[name][e]) for name in self.NAMES} | {"lr": lr})
               for e in np.flatnonzero(self.sums["samples"])]
        self.sums = {name: np.zeros(self.n_envs) for name in self.NAMES}
        self.updates = 0
        return out


def episode_record(room, success, steps, collisions, shortest_path) -> tuple[int, dict]:
    """(room, result): a finished episode as both engines report it to the metrics."""
    return int(room), {"success": bool(success), "length": int(steps), "collisions": int(collisions),
                       "shortest_path": int(shortest_path)}
