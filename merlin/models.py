"""MERLIN and the Zhu et al. 2017 baseline: networks over a current view and a target view.

Both take ``current`` and ``target`` as ``(B, 3, S, S)`` float tensors in [0, 1] and share
one convolutional feature extractor over the two images (a Siamese network). Pretrained
ResNet-50 features, which Zhu et al. used, cannot be downloaded here, so the baseline runs on
the same extractor as MERLIN, trained from scratch: a documented deviation from the paper.
"""

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .config import MIN_IMAGE_SIZE


class FeatureExtractor(nn.Module):
    """E_f: a small CNN applied with the same weights to both images.

    Output: ``(B, feature_dim)``. The flatten size comes from a dummy forward pass.
    """

    #: The smallest input the three convolutions accept.
    MIN_SIZE = MIN_IMAGE_SIZE

    def __init__(self, image_size: int = 64, feature_dim: int = 512):
        super().__init__()
        if image_size < self.MIN_SIZE:
            raise ValueError(f"image_size must be at least {self.MIN_SIZE} pixels for this extractor, got {image_size}")
        self.conv = nn.Sequential(
            nn.Conv2d(3, 32, 8, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            flat = self.conv(torch.zeros(1, 3, image_size, image_size)).shape[1]
        self.linear = nn.Sequential(nn.Linear(flat, feature_dim), nn.ReLU())
        self.feature_dim = feature_dim

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.linear(self.conv(image))


class Merlin(nn.Module):
    """MERLIN: experts blended by attention, and a room classifier on the shared features.

    F(s) = [N_c(E_f(current)), N_t(E_f(target))] with a LayerNorm per branch; expert i gives a
    softmax policy A_i and a value V_i; the attention network gives W = softmax over experts;
    π = Σ_i W_i·A_i and V = Σ_i W_i·V_i; the room classifier RC gives room logits from F(s).
    The RL loss reaches the experts, the attention network and E_f, never RC (RC's output is
    not in it); the RC loss reaches only RC and E_f (nothing else computes RC's input).

    ``gate`` (not in the paper, beyond ``learned``): ``supervised`` adds ``gate_log_weights``
    to the output, for a loss that asks the attention for expert i in room i; ``rc`` makes W
    the room classifier's posterior, detached (the RL loss still never reaches RC), so that
    expert i serves room i as far as RC tells the rooms apart. ``norm=False`` (an ablation):
    no LayerNorm on F(s).
    """

    def __init__(self, n_experts: int, n_rooms: int, image_size: int = 64, feature_dim: int = 512,
                 hidden: int = 512, n_actions: int = 4, aux_actions: bool = False, gate: str = "learned",
                 norm: bool = True):
        super().__init__()
        if gate not in ("learned", "supervised", "rc"):
            raise ValueError(f"gate must be learned, supervised or rc, got {gate!r}")
        if gate != "learned" and n_experts != n_rooms:
            raise ValueError(f"gate {gate} needs one expert per room ({n_rooms}), got {n_experts}")
        self.gate = gate
        self.extractor = FeatureExtractor(image_size, feature_dim)
        # norm False (an ablation, not the paper): F(s) is the extractor's two outputs as they are
        self.norm_current = nn.LayerNorm(feature_dim) if norm else nn.Identity()
        self.norm_target = nn.LayerNorm(feature_dim) if norm else nn.Identity()
        joint = 2 * feature_dim
        self.experts = nn.ModuleList(nn.Sequential(nn.Linear(joint, hidden), nn.ReLU()) for _ in range(n_experts))
        self.expert_policy = nn.ModuleList(nn.Linear(hidden, n_actions) for _ in range(n_experts))
        self.expert_value = nn.ModuleList(nn.Linear(hidden, 1) for _ in range(n_experts))
        self.attention = nn.Sequential(nn.Linear(joint, hidden), nn.ReLU(), nn.Linear(hidden, n_experts))
        self.room_classifier = nn.Sequential(nn.Linear(joint, hidden), nn.ReLU(), nn.Linear(hidden, n_rooms))
        if aux_actions:  # not in the paper: predicts the next-best actions from F(s) (trainer option aux_actions)
            self.action_predictor = nn.Sequential(nn.Linear(joint, hidden), nn.ReLU(), nn.Linear(hidden, n_actions))

    def encode_target(self, target: torch.Tensor, extracted: bool = False) -> torch.Tensor:
        """The target branch of F(s), reusable while the target stays the same."""
        return self.norm_target(target if extracted else self.extractor(target))

    def features(self, current: torch.Tensor, target: torch.Tensor | None = None,
                 target_code: torch.Tensor | None = None, extracted: bool = False) -> torch.Tensor:
        code = self.encode_target(target, extracted) if target_code is None else target_code.expand(len(current), -1)
        return torch.cat([self.norm_current(current if extracted else self.extractor(current)), code], 1)

    def forward(self, current: torch.Tensor, target: torch.Tensor | None = None, env_index=None,
                target_code: torch.Tensor | None = None, act_only: bool = False, extracted: bool = False) -> dict:
        """policy (B, A) probabilities, value (B,), weights (B, n), room_logits (B, rooms).

        ``target_code`` (from :meth:`encode_target`) may stand in for ``target``; ``env_index``
        is accepted for a uniform interface with :class:`Zhu2017` and not used. ``act_only``:
        policy, value and weights only (acting reads nothing else; the room classifier and
        the action predictor are two of the seven 1024-input layers). ``extracted``: ``current``
        and ``target`` are already the extractor's outputs (B, feature_dim), e.g. of views
        several pairs share (:mod:`merlin.pretrain`).
        """
        f = self.features(current, target, target_code, extracted)
        hidden = [expert(f) for expert in self.experts]
        policies = torch.stack([F.softmax(head(h), -1) for head, h in zip(self.expert_policy, hidden)], 1)
        values = torch.stack([head(h).squeeze(-1) for head, h in zip(self.expert_value, hidden)], 1)
        room_logits = None
        if self.gate == "rc":
            room_logits = self.room_classifier(f)
            weights = F.softmax(room_logits, -1).detach()
        else:
            logits = self.attention(f)
            weights = F.softmax(logits, -1)
        out = {"policy": (weights.unsqueeze(-1) * policies).sum(1), "value": (weights * values).sum(1),
               "weights": weights}
        if act_only:
            return out
        out["room_logits"] = self.room_classifier(f) if room_logits is None else room_logits
        if self.gate == "supervised":
            out["gate_log_weights"] = F.log_softmax(logits, -1)
        if hasattr(self, "action_predictor"):
            out["action_logits"] = self.action_predictor(f)
        return out


def room_loss(room_logits: torch.Tensor, room: torch.Tensor, kind: str = "paper", reduce: bool = True) -> torch.Tensor:
    """L_rc: the paper's 1 − RC(F(s))·M_τ (M_τ one-hot), or cross-entropy; the batch mean,
    or one value per sample with ``reduce=False``."""
    if kind == "paper":
        loss = 1 - F.softmax(room_logits, -1).gather(1, room.unsqueeze(1)).squeeze(1)
    elif kind == "cross_entropy":
        loss = F.cross_entropy(room_logits, room, reduction="none")
    else:
        raise ValueError(f"room loss must be 'paper' or 'cross_entropy', got {kind!r}")
    return loss.mean() if reduce else loss


def action_loss(action_logits: torch.Tensor, optimal: torch.Tensor) -> torch.Tensor:
    """Per sample, −log of the probability the prediction gives the next-best actions
    (``optimal``, (B, A) bool: every action on some shortest path; several may be)."""
    log_probs = F.log_softmax(action_logits, -1)
    return -torch.logsumexp(log_probs.masked_fill(~optimal, float("-inf")), -1)


class Zhu2017(nn.Module):
    """Zhu et al. 2017's target-driven actor-critic on MERLIN's feature extractor.

    Siamese ``width``-unit layer with shared weights on both branches, a ``width``-unit fusion
    layer, then per head a ``width``-unit hidden layer with policy and value outputs (Zhu et
    al.: 512). ``heads = 1`` is the Joint Expert (all environments) or an Expert_i (one);
    ``heads = n`` selects the head by the true environment id (an oracle: the agent is told
    where it is). For the ablations, not in Zhu et al.: ``norm`` puts a LayerNorm on each
    siamese branch (MERLIN's normalisation of F(s)); ``n_rooms > 0`` adds a room classifier
    on the two branches (MERLIN's RC: its loss reaches only itself, the siamese layer and the
    extractor); ``aux_actions`` an action predictor on the fused layer, or with ``aux_input =
    "siamese"`` on the two branches side by side (the level of MERLIN's F(s), where MERLIN's
    predictor reads: its loss then reaches the siamese layer and the extractor, not the fusion).
    """

    def __init__(self, heads: int = 1, image_size: int = 64, feature_dim: int = 512, n_actions: int = 4,
                 aux_actions: bool = False, width: int = 512, norm: bool = False, n_rooms: int = 0,
                 aux_input: str = "fused"):
        super().__init__()
        if aux_input not in ("fused", "siamese"):
            raise ValueError(f"aux_input must be fused or siamese, got {aux_input!r}")
        self.aux_input = aux_input
        self.extractor = FeatureExtractor(image_size, feature_dim)
        self.siamese = nn.Sequential(nn.Linear(feature_dim, width), nn.ReLU())
        if norm:
            self.norm_current, self.norm_target = nn.LayerNorm(width), nn.LayerNorm(width)
        self.fusion = nn.Sequential(nn.Linear(2 * width, width), nn.ReLU())
        self.hidden = nn.ModuleList(nn.Sequential(nn.Linear(width, width), nn.ReLU()) for _ in range(heads))
        self.policy_head = nn.ModuleList(nn.Linear(width, n_actions) for _ in range(heads))
        self.value_head = nn.ModuleList(nn.Linear(width, 1) for _ in range(heads))
        if n_rooms:
            self.room_classifier = nn.Sequential(nn.Linear(2 * width, width), nn.ReLU(), nn.Linear(width, n_rooms))
        if aux_actions:  # not in Zhu et al.: predicts the next-best actions from the fused layer (or the branches)
            inputs = width if aux_input == "fused" else 2 * width
            self.action_predictor = nn.Sequential(nn.Linear(inputs, width), nn.ReLU(), nn.Linear(width, n_actions))

    def _branch(self, image: torch.Tensor, norm: str, extracted: bool = False) -> torch.Tensor:
        code = self.siamese(image if extracted else self.extractor(image))
        return getattr(self, norm)(code) if hasattr(self, norm) else code

    def encode_target(self, target: torch.Tensor, extracted: bool = False) -> torch.Tensor:
        """The target branch before fusion, reusable while the target stays the same."""
        return self._branch(target, "norm_target", extracted)

    def forward(self, current: torch.Tensor, target: torch.Tensor | None = None,
                env_index: torch.Tensor | None = None, target_code: torch.Tensor | None = None,
                act_only: bool = False, extracted: bool = False) -> dict:
        """policy (B, A), value (B,), and the auxiliary outputs the model has (room_logits,
        action_logits) unless ``act_only``; ``extracted`` as :meth:`Merlin.forward`'s."""
        code = self.encode_target(target, extracted) if target_code is None else target_code.expand(len(current), -1)
        both = torch.cat([self._branch(current, "norm_current", extracted), code], 1)
        fused = self.fusion(both)
        extra = {}
        if hasattr(self, "action_predictor") and not act_only:
            extra["action_logits"] = self.action_predictor(fused if self.aux_input == "fused" else both)
        if hasattr(self, "room_classifier") and not act_only:
            extra["room_logits"] = self.room_classifier(both)
        if len(self.hidden) == 1:
            h = self.hidden[0](fused)
            return {"policy": F.softmax(self.policy_head[0](h), -1), "value": self.value_head[0](h).squeeze(-1)} | extra
        if env_index is None:
            raise ValueError("a Zhu2017 model with per-environment heads needs env_index")
        policy = torch.empty(len(fused), self.policy_head[0].out_features, device=fused.device)
        value = torch.empty(len(fused), device=fused.device)
        for head in env_index.unique().tolist():
            rows = env_index == head
            h = self.hidden[head](fused[rows])
            policy[rows] = F.softmax(self.policy_head[head](h), -1)
            value[rows] = self.value_head[head](h).squeeze(-1)
        return {"policy": policy, "value": value} | extra


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def build_model(config, n_envs: int) -> torch.nn.Module:
    """The model a TrainConfig describes, for ``n_envs`` environments."""
    aux = config.aux_actions > 0
    if config.model == "merlin":
        return Merlin(n_experts=config.experts or n_envs, n_rooms=n_envs, image_size=config.image_size,
                      feature_dim=config.feature_dim, hidden=config.hidden, aux_actions=aux,
                      gate=getattr(config, "gate", "learned"), norm=getattr(config, "merlin_norm", True))
    return Zhu2017(heads=n_envs if config.zhu_heads == "per-env" else 1, image_size=config.image_size,
                   feature_dim=config.feature_dim, aux_actions=aux, width=config.zhu_width, norm=config.zhu_norm,
                   n_rooms=n_envs if config.zhu_room_classifier else 0,
                   aux_input=getattr(config, "zhu_aux_input", "fused"))


def images(batch) -> torch.Tensor:
    """(B, S, S, 3) uint8 (an array, or a tensor on any device) -> (B, 3, S, S) float in [0, 1]."""
    if torch.is_tensor(batch):
        return batch.permute(0, 3, 1, 2).float().div_(255)
    return torch.from_numpy(np.ascontiguousarray(batch)).permute(0, 3, 1, 2).float().div_(255)
