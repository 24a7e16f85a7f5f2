"""The learner core both training engines share (the A3C workers of :mod:`merlin.trainer`
and the synchronous learner of :mod:`merlin.sync`): n-step returns, the actor-critic loss
of a rollout batch, the learning-rate schedule, and the per-environment sums of the loss
terms that the metrics report."""

import numpy as np
import torch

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


def a3c_loss(model, config: TrainConfig, current, target, actions, rooms, returns, optimal=None):
    """(loss, per-sample terms) of one rollout batch of B samples, as the workers learn from it.

    current, target : (B, 3, S, S) images; actions, rooms : (B,) int64; returns : (B,) the
    n-step returns; optimal : (B, 4) bool, the next-best actions (needed with ``aux_actions``).
    Per sample: −log π(a)·A + value_weight·½A² − entropy·H(π), with the advantage A = R − V
    detached in the policy term, + room_weight·L_rc for MERLIN, + aux_actions·L_act when
    that option is on; summed over the samples, or their mean with ``loss_reduction =
    "mean"``. The RL terms use only the policy and the value, so they never reach the room
    classifier or the action predictor; L_rc uses only the room logits, L_act only the
    predicted action logits.
    """
    out = model(current, target, env_index=rooms)
    policy = out["policy"].clamp_min(1e-8)
    log_prob = policy.log().gather(1, actions.reshape(-1, 1)).squeeze(1)
    advantage = returns - out["value"]
    terms = {"policy_loss": -(log_prob * advantage.detach()), "value_loss": 0.5 * advantage.pow(2),
             "entropy": -(policy * policy.log()).sum(1)}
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
    loss = per_sample.mean() if config.loss_reduction == "mean" else per_sample.sum()
    return loss, terms


def learning_rate(config: TrainConfig, step: int) -> float:
    """The learning rate at env step ``step``: ``linear`` decays it to 0 at ``config.steps``
    (so a convergence step depends on the budget given), ``constant`` keeps ``config.lr``."""
    if config.lr_schedule == "constant":
        return config.lr
    return config.lr * max(0.0, 1.0 - step / config.steps)


def _fresh_stats(n_envs: int) -> dict:
    """Per-environment sums of the loss terms over a worker's recent updates."""
    stats = {name: np.zeros(n_envs) for name in ("policy_loss", "value_loss", "entropy", "rc_loss", "rc_correct",
                                                  "action_loss", "samples")}
    stats["updates"] = 0
    return stats
