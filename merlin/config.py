"""The one typed configuration of ``gridnav train``: defaults here, a TOML or YAML file, CLI overrides.

Every run saves its resolved configuration as ``RUN/config.json``; unknown keys are refused.
"""

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from gridnav.errors import GridnavError

MODELS = ("merlin", "zhu2017")


@dataclass
class TrainConfig:
    """Training options. Defaults follow Zhu et al. 2017 and the paper where they say."""

    data: list = field(default_factory=list)   # grid files, one environment each
    model: str = "merlin"              # merlin | zhu2017
    steps: int = 100_000               # environment steps, all workers together
    workers: int = 2                   # A3C worker processes, split equally across environments
    envs_per_worker: int = 16          # episodes a worker steps in lockstep (1: classic A3C, one at a time)
    seed: int = 0
    image_size: int = 64               # views are resized once to image_size x image_size
    max_steps: int = 200               # t_lm, the episode step limit
    t_max: int = 5                     # n-step return length (Zhu et al.)
    gamma: float = 0.99
    entropy: float = 0.01              # entropy bonus weight
    value_weight: float = 0.5
    grad_clip: float = 40.0            # gradient-norm clip
    optimizer: str = "rmsprop"         # rmsprop | adam
    lr: float = 7e-4                   # decays linearly to 0 over `steps`
    rmsprop_alpha: float = 0.99
    rmsprop_eps: float = 0.1
    feature_dim: int = 512
    hidden: int = 512
    experts: int = 0                   # MERLIN experts; 0: one per environment
    room_loss: str = "paper"           # paper (1 - RC·M) | cross_entropy
    room_weight: float = 1.0
    zhu_heads: str = "shared"          # shared (Joint Expert / Expert_i) | per-env (oracle)
    p_stp: float = 0.01
    p_cr: float = 0.1
    r_ter: float = 10.0
    p_ter: float = 1.0
    targets: list | None = None        # per environment, a list of target states (or null)
    window: int = 100                  # episodes in the rolling success rate
    converged_at: float = 0.99         # convergence: every environment's rolling success >= this
    stop_at_convergence: bool = False
    log_every: int = 2000              # steps between metrics rows and checkpoints

    def check(self):
        if self.model not in MODELS:
            raise GridnavError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if not self.data:
            raise GridnavError("no training data: pass --data FILE.h5 [FILE.h5 ...] (grid files)")
        if self.optimizer not in ("rmsprop", "adam"):
            raise GridnavError(f"optimizer must be rmsprop or adam, got {self.optimizer!r}")
        if self.room_loss not in ("paper", "cross_entropy"):
            raise GridnavError(f"room_loss must be paper or cross_entropy, got {self.room_loss!r}")
        if self.zhu_heads not in ("shared", "per-env"):
            raise GridnavError(f"zhu_heads must be shared or per-env, got {self.zhu_heads!r}")
        for name in ("steps", "workers", "envs_per_worker", "t_max", "max_steps", "window", "log_every", "image_size"):
            if getattr(self, name) < 1:
                raise GridnavError(f"{name} must be at least 1, got {getattr(self, name)}")
        missing = [str(p) for p in self.data if not Path(p).is_file()]
        if missing:
            raise GridnavError(f"{missing[0]}: no such grid file (--data)")
        if self.targets is not None and len(self.targets) != len(self.data):
            raise GridnavError(f"targets lists {len(self.targets)} environments but --data has {len(self.data)}")

    def to_dict(self) -> dict:
        return asdict(self)


def config_from_dict(values: dict, source: str) -> TrainConfig:
    """A TrainConfig from a mapping, refusing unknown keys (named with their source)."""
    known = {f.name for f in fields(TrainConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise GridnavError(f"{source}: unknown option(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    return TrainConfig(**values)


def read_config_file(path) -> dict:
    """The mapping in a TOML (.toml) or YAML (.yaml, .yml) or JSON (.json) file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise GridnavError(f"{path}: cannot read the config ({error.strerror})") from None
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
        raise GridnavError(f"{path}: cannot parse the config: {' '.join(str(error).split())[:300]}") from None
    if not isinstance(values, dict):
        raise GridnavError(f"{path}: expected a mapping of option names to values")
    return values
