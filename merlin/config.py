"""The one typed configuration of ``gridnav train``: defaults here, a TOML or YAML file, CLI overrides.

Every run saves its resolved configuration as ``RUN/config.json``; unknown keys are refused,
and every value is checked for its type and range when a :class:`TrainConfig` is made
(:data:`LIMITS`), whatever it came from: a file, the command line or a checkpoint.
"""

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from gridnav.data.remote import is_url
from gridnav.env.rewards import Rewards
from gridnav.errors import GridnavError, one_line, read_text

MODELS = ("merlin", "zhu2017")
#: The smallest input the feature extractor takes (its last feature map is then 1x1).
MIN_IMAGE_SIZE = 36
CHOICES = {"model": MODELS, "optimizer": ("rmsprop", "adam"), "room_loss": ("paper", "cross_entropy"),
           "zhu_heads": ("shared", "per-env"), "lr_schedule": ("linear", "constant"),
           "loss_reduction": ("sum", "mean"), "converge_on": ("training", "evaluation"),
           "algo": ("a3c", "a2c", "ppo"), "gate": ("learned", "supervised", "rc"),
           "zhu_aux_input": ("fused", "siamese"), "pretrain_rooms": ("uniform", "pairs"),
           "pretrain_schedule": ("constant", "cosine")}
#: (type, lowest, highest, whether the lowest is excluded) of every numeric option. The upper
#: limits keep a typo from asking for terabytes (image_size), hanging (envs_per_worker) or
#: exhausting memory with processes (workers).
LIMITS = {
    "steps": (int, 0, 10**12, False), "workers": (int, 1, 64, False), "envs_per_worker": (int, 1, 256, False),
    "seed": (int, 0, 2**31 - 1, False), "image_size": (int, MIN_IMAGE_SIZE, 512, False),
    "max_steps": (int, 1, 10**6, False),
    "t_max": (int, 1, 10**4, False), "gamma": (float, 0.0, 1.0, True), "entropy": (float, 0.0, 1e3, False),
    "value_weight": (float, 0.0, 1e3, False), "grad_clip": (float, 0.0, 1e9, True), "lr": (float, 0.0, 1.0, True),
    "rmsprop_alpha": (float, 0.0, 1.0, True), "rmsprop_eps": (float, 0.0, 1e3, True),
    "feature_dim": (int, 1, 8192, False), "hidden": (int, 1, 8192, False), "experts": (int, 0, 64, False),
    "room_weight": (float, 0.0, 1e3, False), "p_stp": (float, 0.0, 1e6, False), "p_cr": (float, 0.0, 1e6, False),
    "r_ter": (float, 0.0, 1e6, False), "p_ter": (float, 0.0, 1e6, False), "window": (int, 1, 10**6, False),
    "converged_at": (float, 0.0, 1.0, True), "log_every": (int, 1, 10**12, False),
    "checkpoint_every": (int, 1, 10**12, False), "finish_steps": (int, 0, 10**12, False),
    "finish_lr_factor": (float, 0.0, 1.0, True),
    "shaping": (float, 0.0, 1e3, False), "aux_actions": (float, 0.0, 1e3, False), "imitation": (float, 0.0, 1e3, False),
    "zhu_width": (int, 1, 8192, False), "eval_every": (int, 0, 10**12, False),
    "eval_episodes": (int, 1, 10**6, False),
    "ppo_epochs": (int, 1, 1000, False), "ppo_minibatches": (int, 1, 10**6, False),
    "ppo_clip": (float, 0.0, 10.0, True), "gae_lambda": (float, 0.0, 1.0, False),
    "curriculum_steps": (int, 0, 10**12, False), "gate_weight": (float, 0.0, 1e3, False),
    "pretrain_samples": (int, 0, 10**12, False), "pretrain_lr": (float, 0.0, 1.0, True),
    "pretrain_share": (int, 1, 256, False), "pretrain_localise": (float, 0.0, 1e3, False),
}
#: The on/off options.
SWITCHES = ("stop_at_convergence", "zhu_norm", "zhu_room_classifier", "merlin_norm")

#: Each option's meaning, as ``gridnav train --help`` shows it (the fields below carry a comment only
#: where they add to it).
HELP = {
    "model": "merlin or the Zhu et al. 2017 baseline.",
    "algo": "a3c: hogwild worker processes (the paper's); a2c: one synchronous learner on a GridVectorEnv of "
            "workers x envs-per-worker episodes, on any --device; ppo: that learner with PPO's clipped objective, "
            "GAE and several epochs of minibatches over each rollout.",
    "ppo_epochs": "ppo: passes over each rollout.",
    "ppo_minibatches": "ppo: minibatches each pass splits the rollout into (one update each).",
    "ppo_clip": "ppo: the clip range epsilon of the probability ratio.",
    "gae_lambda": "ppo: lambda of the generalised advantage estimate (1: the n-step returns of a2c).",
    "steps": "Environment steps, all workers together; 0 with --pretrain-samples: the imitation pretraining "
             "alone (a run of its weights, to evaluate or to start other runs from with --init-from).",
    "workers": "A3C worker processes.",
    "envs_per_worker": "Episodes a worker steps in lockstep; 1 is classic A3C.",
    "seed": "Seed of the run (the first seed of an experiment).",
    "image_size": "Input size of the views.",
    "max_steps": "Episode step limit t_lm, in training and evaluation.",
    "t_max": "n-step return length.",
    "lr": "Learning rate.",
    "lr_schedule": "constant: independent of the budget; linear: decayed to 0 over --steps.",
    "loss_reduction": "The loss over a rollout batch's samples.",
    "grad_clip": "Gradient-norm clip.",
    "rmsprop_eps": "RMSprop's eps.",
    "optimizer": "The optimiser, shared by the workers.",
    "shaping": "Potential-based reward shaping from the shortest path, w·(d(s) − γ·d(s')); 0: the paper's reward.",
    "aux_actions": "Weight of an auxiliary next-best-action loss; 0: none, as in the paper.",
    "imitation": "Weight of a next-best-action loss on the policy itself (-log of the probability it gives the "
                 "shortest paths' actions, on the states it visits); 0: none, as in the paper.",
    "curriculum_steps": "A start-target distance curriculum: over the first this many env steps, a training "
                        "episode starts at most a growing share of its room's largest distance from its target "
                        "(1 action at first, the whole room at the end); convergence on the training episodes is "
                        "judged only on episodes that end after it; 0: none, as in the paper.",
    "pretrain_samples": "Imitation pretraining: before the first env step, this many (start view, target view) "
                        "pairs drawn as episodes start, each teaching the policy the shortest paths' next actions "
                        "(supervised, batches of 256, its own Adam at --pretrain-lr; an oracle, as --imitation); its "
                        "seconds count in the run's training time; 0: none, as in the paper.",
    "init_from": "Start a new run from the weights of another run (its folder or its checkpoint.pt), trained with "
                 "the same model options on as many environments, with --pretrain-samples 0 (its weights are not "
                 "pretrained again); the optimiser, step count and episode history start fresh [default: the "
                 "seed's initial weights].",
    "pretrain_lr": "Adam's learning rate of the imitation pretraining (--pretrain-samples).",
    "pretrain_rooms": "The imitation pretraining's rooms: uniform (each as likely, as an episode's reset draws "
                      "them) or pairs (in proportion to their (start, target) pairs, so a large room's many long "
                      "paths get their share).",
    "pretrain_share": "The imitation pretraining's pairs per view: 1, every pair its own start and target views; "
                      "k > 1, each start view paired with k targets and each target with k starts, so the CNN "
                      "runs on about 2 x 256 / k views a batch.",
    "pretrain_localise": "The imitation pretraining's localisation loss: the weight of the cross-entropy of a "
                         "linear head on the CNN's output naming the state each view shows (the head is discarded "
                         "after the pretraining); 0: none.",
    "pretrain_schedule": "The imitation pretraining's learning rate: constant, or cosine (decayed to 0 over "
                         "--pretrain-samples).",
    "experts": "MERLIN experts, 0 for one per environment.",
    "gate": "MERLIN's gate over the experts: learned (the paper's attention network, trained by the RL loss "
            "alone); supervised (the same, plus a loss that asks it to pick expert i in room i, weight "
            "--gate-weight); rc (the room classifier's posterior, without gradient, so expert i is room i's). "
            "supervised and rc need one expert per environment.",
    "gate_weight": "gate supervised: the weight of its loss, -log of the attention weight of the room's expert.",
    "room_loss": "The room classifier's loss.",
    "merlin_norm": "MERLIN's LayerNorm on each branch of F(s), as in the paper; --no-merlin-norm: without it "
                   "(an ablation).",
    "zhu_aux_input": "zhu2017 with --aux-actions: the action predictor reads the fused layer (fused), or the two "
                     "siamese branches side by side (siamese: the level of MERLIN's F(s), which MERLIN's predictor "
                     "reads; an ablation).",
    "zhu_heads": "zhu2017 heads: shared, or one per environment (an oracle).",
    "targets": 'Fixed target states per environment, e.g. "0,5,9;3" (";" between environments, "*" for any) '
               "[default: a random target every episode, the paper's task].",
    "stop_at_convergence": "End (each run) when every environment has converged.",
    "log_every": "Env steps between metrics rows.",
    "finish_steps": "After convergence, train this many env steps more at the learning rate times "
                    "--finish-lr-factor (a finishing phase; with --stop-at-convergence the run stops after it).",
    "finish_lr_factor": "The learning rate's factor in the finishing phase (--finish-steps).",
    "checkpoint_every": "Env steps between checkpoints (written at a metrics row, and at the end; what a kill "
                        "loses at most).",
    "eval_every": "Steps between frozen evaluations of the weights (RUN/evaluations.csv); 0: none.",
    "eval_episodes": "Episodes of each frozen evaluation, split over the environments.",
    "converge_on": "What convergence is judged on: the training episodes' rolling success, or the frozen "
                   "evaluations (needs --eval-every).",
}


#: The imitation pretraining's pairs by default (the four rooms' measured recipe, results/README.md).
PRETRAIN_DEFAULT = 1_000_000


@dataclass
class TrainConfig:
    """Training options; what each means is in :data:`HELP`. The defaults are the paper's
    method (Zhu et al. 2017's and the paper's values where they say) with the options that
    made the paper's task learn best here: 48x48 inputs, potential-based shaping 0.1 and the
    next-best-action loss (``configs/random-targets.toml``, the recipe of the random-target
    runs in results/, states those and turns the next two off), imitation pretraining on
    1,000,000 pairs and the imitation term 1 through the RL phase; ``configs/paper.toml`` is
    the paper's method itself."""

    data: list = field(default_factory=list)  # grid files, one environment each
    model: str = "merlin"
    algo: str = "a3c"
    steps: int = 100_000
    workers: int = 2                   # split equally across environments
    envs_per_worker: int = 16
    seed: int = 0
    image_size: int = 48               # views are resized once to image_size x image_size (paper.toml: 64)
    max_steps: int = 200
    t_max: int = 5                     # Zhu et al.'s
    gamma: float = 0.99
    entropy: float = 0.01              # entropy bonus weight
    value_weight: float = 0.5
    grad_clip: float = 40.0
    optimizer: str = "rmsprop"
    lr: float = 7e-4
    lr_schedule: str = "constant"
    loss_reduction: str = "sum"        # sum: as before this option existed
    rmsprop_alpha: float = 0.99
    rmsprop_eps: float = 0.1
    feature_dim: int = 512
    hidden: int = 512
    experts: int = 0
    gate: str = "learned"              # learned: the paper's attention network
    gate_weight: float = 1.0
    merlin_norm: bool = True           # False: MERLIN without its LayerNorm on F(s)
    room_loss: str = "paper"           # paper: 1 − RC·M
    room_weight: float = 1.0
    zhu_heads: str = "shared"          # shared: the Joint Expert and Expert_i; per-env: an oracle
    zhu_width: int = 512               # zhu2017's layer width (Zhu et al.: 512)
    zhu_norm: bool = False             # zhu2017 + a LayerNorm per siamese branch, as MERLIN normalises F(s)
    zhu_room_classifier: bool = False  # zhu2017 + MERLIN's room classifier and its loss (room_loss, room_weight)
    zhu_aux_input: str = "fused"       # siamese: zhu2017's action predictor at MERLIN's F(s) level
    p_stp: float = Rewards.p_stp       # the reward's terms: gridnav.env.rewards.Rewards says why these values
    p_cr: float = Rewards.p_cr
    r_ter: float = Rewards.r_ter
    p_ter: float = Rewards.p_ter
    shaping: float = 0.1               # the paper's reward has none (paper.toml: 0)
    aux_actions: float = 1.0           # the paper has no auxiliary loss (paper.toml: 0)
    imitation: float = 1.0             # not in the paper: the policy imitates the shortest paths (paper.toml: 0)
    curriculum_steps: int = 0          # not in the paper: near targets first
    pretrain_samples: int = PRETRAIN_DEFAULT  # not in the paper: imitation of the shortest paths first (paper.toml: 0)
    pretrain_lr: float = 1e-3
    pretrain_rooms: str = "uniform"
    pretrain_schedule: str = "constant"
    pretrain_share: int = 1
    pretrain_localise: float = 0.0
    init_from: str | None = None       # a run's weights to start from (its folder or checkpoint.pt)
    targets: list | None = None        # null: any state, per environment
    window: int = 100                  # episodes in the rolling success rate
    converged_at: float = 0.99         # convergence: every environment's rolling success >= this
    stop_at_convergence: bool = False
    eval_every: int = 0
    eval_episodes: int = 200
    converge_on: str = "training"
    log_every: int = 2000
    checkpoint_every: int = 50000
    finish_steps: int = 0
    finish_lr_factor: float = 0.1
    ppo_epochs: int = 4                # algo ppo (Schulman et al. 2017's defaults)
    ppo_minibatches: int = 4
    ppo_clip: float = 0.2
    gae_lambda: float = 0.95

    def __post_init__(self):
        for name, (kind, low, high, open_low) in LIMITS.items():
            setattr(self, name, _number(name, getattr(self, name), kind, low, high, open_low))
        for name, choices in CHOICES.items():
            if getattr(self, name) not in choices:
                raise GridnavError(f"{name} must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        for name in SWITCHES:
            if not isinstance(getattr(self, name), bool):
                raise GridnavError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if not isinstance(self.data, (list, tuple)) or not all(isinstance(p, str) for p in self.data):
            raise GridnavError(f"data must be a list of grid file paths, got {self.data!r}")
        self.data = list(self.data)
        if self.init_from is not None and not (isinstance(self.init_from, str) and self.init_from):
            raise GridnavError(f"init_from must be the path of a run folder or its checkpoint.pt, got "
                               f"{self.init_from!r}")
        if self.targets is not None:
            if not isinstance(self.targets, (list, tuple)) or not all(
                    t is None or (isinstance(t, (list, tuple)) and t and all(
                        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in t)) for t in self.targets):
                raise GridnavError(f"targets must be a list with, per environment, a list of state numbers or "
                                   f"null, got {self.targets!r}")
            self.targets = [None if t is None else list(t) for t in self.targets]

    def env_targets(self, index: int) -> list[int] | None:
        """The fixed target states of environment ``index``; None where any state is a target."""
        chosen = self.targets[index] if self.targets is not None and index < len(self.targets) else None
        return None if chosen is None else list(chosen)

    def rewards(self, shaped: bool = True) -> Rewards:
        """The environment's reward for this run; ``shaped=False``: the paper's, without shaping
        (evaluations report success and SPL, which do not depend on it)."""
        return Rewards(self.p_stp, self.p_cr, self.r_ter, self.p_ter, self.shaping if shaped else 0.0, self.gamma)

    def check(self):
        """What a run needs beyond the values' own types and ranges (which ``__post_init__``
        refuses already): options that depend on each other, and data that exists."""
        if self.converge_on == "evaluation" and not self.eval_every:
            raise GridnavError("converge_on evaluation judges convergence on the frozen evaluations: set eval_every "
                               "(--eval-every STEPS) too")
        if self.steps == 0 and not self.pretrain_samples:
            raise GridnavError("steps 0 trains nothing: it is for the imitation pretraining alone; pass "
                               "--pretrain-samples N too, or --steps N > 0")
        if self.init_from is not None and not Path(self.init_from).exists():
            raise GridnavError(f"{self.init_from}: no such run folder or checkpoint (--init-from)")
        if self.init_from is not None and self.pretrain_samples:
            default = " (the default)" if self.pretrain_samples == PRETRAIN_DEFAULT else ""
            raise GridnavError(f"{self.init_from}: --init-from starts from this run's weights, and pretrain_samples "
                               f"{self.pretrain_samples:,}{default} would pretrain them again first: pass "
                               f"--pretrain-samples 0 with --init-from")
        if not self.data:
            raise GridnavError("no training data: pass --data FILE.h5 [FILE.h5 ...] (grid files)")
        missing = [str(p) for p in self.data if not is_url(p) and not Path(p).is_file()]
        if missing:
            raise GridnavError(f"{missing[0]}: no such grid file (--data)")
        if self.algo == "ppo" and (self.t_max * self.workers * self.envs_per_worker) % self.ppo_minibatches:
            raise GridnavError(f"ppo_minibatches {self.ppo_minibatches} does not divide a rollout's "
                               f"{self.t_max * self.workers * self.envs_per_worker} samples (t_max x workers x "
                               f"envs_per_worker) into equal minibatches")
        if self.gate != "learned" and (self.model != "merlin" or self.experts not in (0, len(self.data))):
            raise GridnavError(f"gate {self.gate} gives expert i to room i: it needs --model merlin with one expert "
                               f"per environment (--experts 0 or {len(self.data)}), got --model {self.model} "
                               f"--experts {self.experts}")
        if self.targets is not None and len(self.targets) != len(self.data):
            raise GridnavError(f"targets lists {len(self.targets)} environments but --data has {len(self.data)}")

    def to_dict(self) -> dict:
        return asdict(self)


def _number(name, value, kind, low, high, open_low):
    """``value`` as a ``kind`` in range, or a GridnavError saying what was expected and found."""
    low_text = f"> {low:g}" if open_low else f">= {low:g}"
    wanted = f"{'a whole number' if kind is int else 'a number'} {low_text} and <= {high:g}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GridnavError(f"{name} must be {wanted}, got {value!r}")
    if not math.isfinite(value):
        raise GridnavError(f"{name} must be {wanted}, got {value!r}")
    if kind is int:
        if value != int(value):
            raise GridnavError(f"{name} must be {wanted}, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    if value < low or (open_low and value == low) or value > high:
        raise GridnavError(f"{name} must be {wanted}, got {value!r}")
    return value


def config_from_dict(values: dict, source: str) -> TrainConfig:
    """A TrainConfig from a mapping, refusing unknown keys and bad values (named with their source)."""
    if not isinstance(values, dict):
        raise GridnavError(f"{source}: expected a mapping of option names to values, got {type(values).__name__}")
    known = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(map(str, values)) - known)
    if unknown:
        raise GridnavError(f"{source}: unknown option(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    try:
        return TrainConfig(**values)
    except GridnavError as error:
        raise GridnavError(f"{source}: {error}") from None


#: What a saved configuration (a run's ``config.json``, a checkpoint's) that lacks an option
#: meant: the behaviour before the option existed, which is not always today's default.
BEFORE_OPTION = {"algo": "a3c", "lr_schedule": "linear", "loss_reduction": "sum", "grad_clip": 40.0, "rmsprop_eps": 0.1,
                 "shaping": 0.0, "aux_actions": 0.0, "imitation": 0.0, "pretrain_samples": 0, "zhu_width": 512,
                 "zhu_norm": False, "zhu_room_classifier": False, "merlin_norm": True, "zhu_aux_input": "fused"}


def saved_config(values: dict, source: str) -> TrainConfig:
    """The TrainConfig of a saved run: as :func:`config_from_dict`, an option the run did not
    record taking the value it had before it was added (:data:`BEFORE_OPTION`)."""
    if isinstance(values, dict):
        values = {k: v for k, v in BEFORE_OPTION.items() if k not in values} | values
    return config_from_dict(values, source)


def config_with_options(path, options: dict) -> TrainConfig:
    """The TrainConfig of a config file (or none) with the command line's ``options`` over it."""
    values = read_config_file(path) if path else {}
    values.update(options)
    return config_from_dict(values, str(path or "the command line"))


def read_config_file(path) -> dict:
    """The mapping in a TOML (.toml) or YAML (.yaml, .yml) or JSON (.json) file."""
    path = Path(path)
    text = read_text(path, "config")
    try:
        if path.suffix == ".toml":
            import tomllib

            values = tomllib.loads(text)
        elif path.suffix in (".yaml", ".yml"):
            import yaml

            values = yaml.safe_load(text) or {}
        elif path.suffix == ".json":
            values = json.loads(text)
        else:
            raise GridnavError(f"{path}: a config file is .toml, .yaml or .json")
    except GridnavError:
        raise
    except Exception as error:  # the parsers' own error types differ
        raise GridnavError(f"{path}: cannot parse the config: {one_line(error)[:300]}") from None
    if not isinstance(values, dict):
        raise GridnavError(f"{path}: expected a mapping of option names to values")
    return values
