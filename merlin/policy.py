"""A trained policy for a robot: a run folder in, an action for two camera images out.

    policy = Policy.load("runs/demo/merlin")
    decision = policy.act(current_rgb, target_rgb)   # uint8 (H, W, 3) RGB arrays of any size
    decision.action, decision.index                  # "forward", 0
    decision.probabilities                           # (4,) over gridnav.data.schema.ACTION_NAMES
    decision.attention, decision.room                # MERLIN: expert weights, predicted room
    policy.run_targets(env_index)                    # the states the run was trained toward (None: any)

Images are brought to the run's input size as the training views were: a square image is
resized with OpenCV's INTER_AREA (as :func:`gridnav.env.load_environments` does), any other
is first centre-cropped to a square (as ``import-real`` crops photos to its stored size).
Actions are sampled from the policy by default, as in training and ``gridnav evaluate``
(seeded); ``greedy=True`` takes the most likely one. On the random-target task the
greedy policies here succeed far less often than sampled ones (``results/README.md``).
The target's encoding is kept while the target image stays the same. CPU, one thread by
default: ``tools/bench_policy.py`` measures the latency of one decision.
"""

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from gridnav.data.schema import ACTION_NAMES
from gridnav.errors import GridnavError

from .evaluate import load_run
from .models import images


@dataclass(frozen=True)
class Decision:
    """What the policy chose, and why: ``probabilities`` (4,) over ACTION_NAMES; MERLIN's
    ``attention`` (n experts,) and ``room`` (the room classifier's choice) with
    ``room_probabilities``; None for a model without them."""

    action: str
    index: int
    probabilities: np.ndarray
    attention: np.ndarray | None
    room: int | None
    room_probabilities: np.ndarray | None


class Policy:
    """A trained MERLIN or Zhu2017 model acting on camera images (see the module docstring)."""

    def __init__(self, model, config, *, greedy: bool = False, seed: int = 0, env_index: int | None = None,
                 threads: int | None = 1):
        self.model, self.config, self.greedy, self.env_index = model.eval(), config, greedy, env_index
        self.size = int(config.image_size)
        self._generator = torch.Generator().manual_seed(int(seed))
        self._target = (None, None)  # (digest of the resized target, its code)
        if threads:
            torch.set_num_threads(threads)
        if config.model == "zhu2017" and config.zhu_heads == "per-env" and env_index is None:
            raise GridnavError("this run has one head per environment (zhu_heads per-env): pass env_index, the "
                               "environment's position in the run's training files")

    @classmethod
    def load(cls, run, **options) -> "Policy":
        """The policy of the checkpoint in the run folder ``run`` (loaded with weights_only)."""
        config, model, _ = load_run(Path(run))
        return cls(model, config, **options)

    def run_targets(self, env_index: int | None = None) -> list[int] | None:
        """The target states the run was trained toward in environment ``env_index`` (default:
        the policy's own), as ``drive``, ``evaluate`` and ``plot-policy`` use them; None for a run
        trained on a random target every episode (any state is a target)."""
        index = self.env_index if env_index is None else env_index
        if index is None and self.config.targets is not None and len(self.config.targets) > 1:
            raise GridnavError("this run has fixed targets per environment: pass env_index, the environment's "
                               "position in the run's training files")
        return self.config.env_targets(index or 0)

    def prepare(self, rgb, what: str = "image") -> np.ndarray:
        """``rgb`` as the model's input: (size, size, 3) uint8, cropped and resized as in training."""
        import cv2

        array = np.asarray(rgb)
        if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3 or min(array.shape[:2]) < 1:
            raise GridnavError(f"the {what} must be a uint8 RGB array of shape (H, W, 3), got "
                               f"{array.dtype} {array.shape}")
        h, w = array.shape[:2]
        if h != w:  # centre crop to a square, as import-real crops photos to its stored size
            side = min(h, w)
            top, left = (h - side) // 2, (w - side) // 2
            array = array[top:top + side, left:left + side]
        if array.shape[0] != self.size:
            array = cv2.resize(np.ascontiguousarray(array), (self.size, self.size), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(array)

    def act(self, current, target) -> Decision:
        """The action for the ``current`` camera image toward the view ``target``."""
        now = self.prepare(current, "current image")
        goal = self.prepare(target, "target image")
        digest = hashlib.blake2b(goal.tobytes(), digest_size=16).digest()
        with torch.no_grad():
            if self._target[0] != digest:
                self._target = (digest, self.model.encode_target(images(goal[None])))
            room = None if self.env_index is None else torch.tensor([int(self.env_index)])
            out = self.model(images(now[None]), env_index=room, target_code=self._target[1])
            probabilities = out["policy"][0]
            index = int(probabilities.argmax()) if self.greedy else \
                int(torch.multinomial(probabilities, 1, generator=self._generator))
        rooms = out.get("room_logits")
        room_probabilities = None if rooms is None else torch.softmax(rooms[0], -1).numpy()
        return Decision(action=ACTION_NAMES[index], index=index, probabilities=probabilities.numpy(),
                        attention=out["weights"][0].numpy() if "weights" in out else None,
                        room=None if room_probabilities is None else int(room_probabilities.argmax()),
                        room_probabilities=room_probabilities)
