"""Checkpoints of training runs (``RUN/checkpoint.pt``): their size, loading with the
structure checked, and restoring weights into a model. Written by :mod:`merlin.trainer`."""

from pathlib import Path

import torch

from gridnav.errors import GridnavError, one_line

from .config import saved_config

CHECKPOINT = "checkpoint.pt"


def checkpoint_bytes(model) -> int:
    """About the size of a checkpoint: the weights and the optimiser's statistics (up to two per weight)."""
    return 3 * sum(t.numel() * t.element_size() for t in model.state_dict().values()) + (1 << 20)


def load_checkpoint(run) -> dict:
    """The checkpoint of a run folder, its structure checked: one line naming the file otherwise."""
    import pickle

    path = Path(run) / CHECKPOINT
    if not path.is_file():
        raise GridnavError(f"{path}: no checkpoint (is {run} a gridnav train run folder?)")
    import zipfile

    if not zipfile.is_zipfile(path):  # torch.save writes a zip archive: anything else is no checkpoint of ours
        raise GridnavError(f"{path}: cannot load the checkpoint (not a PyTorch checkpoint archive); it is probably "
                           f"truncated or not a gridnav checkpoint")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:  # the restricted unpickler met a Python object: never run it
        raise GridnavError(f"{path}: not a gridnav checkpoint: it holds Python objects, not only tensors and plain "
                           f"data, and gridnav does not load those (a file from elsewhere, or tampered with)") from None
    except Exception as error:  # a truncated or foreign file
        raise GridnavError(f"{path}: cannot load the checkpoint ({one_line(error)[:200]}); it is "
                           f"probably truncated or not a gridnav checkpoint") from None
    problem = _checkpoint_problem(checkpoint)
    if problem:
        raise GridnavError(f"{path}: not a gridnav checkpoint: {problem}")
    try:
        saved_config(checkpoint["config"], str(path))
    except GridnavError as error:
        raise GridnavError(f"{error} (in the checkpoint's saved configuration)") from None
    return checkpoint


def _checkpoint_problem(checkpoint) -> str | None:
    """What is wrong with the structure of a loaded checkpoint, or None."""
    if not isinstance(checkpoint, dict):
        return f"expected a mapping, found a {type(checkpoint).__name__}"
    missing = [k for k in ("model", "optimizer", "config", "step", "history") if k not in checkpoint]
    if missing:
        return f"it lacks {', '.join(missing)}"
    model = checkpoint["model"]
    if not isinstance(model, dict) or not model or not all(torch.is_tensor(v) for v in model.values()):
        return "'model' is not a mapping of parameter names to tensors"
    optimizer = checkpoint["optimizer"]
    if not (isinstance(optimizer, dict) and isinstance(optimizer.get("state"), dict)
            and isinstance(optimizer.get("param_groups"), list) and optimizer["param_groups"]):
        return "'optimizer' is not an optimiser state (state and param_groups)"
    if not isinstance(checkpoint["config"], dict):
        return "'config' is not a mapping of options"
    step = checkpoint["step"]
    if isinstance(step, bool) or not isinstance(step, int) or step < 0:
        return f"'step' is {step!r}, expected a whole number >= 0"
    history = checkpoint["history"]
    if not (isinstance(history, dict) and isinstance(history.get("episodes"), list)
            and isinstance(history.get("recent"), list) and len(history["episodes"]) == len(history["recent"])):
        return "'history' lacks the per-environment episode counts and recent results"
    return None


def restore_model(path, model, state: dict):
    """Load saved weights into ``model``, or say that they do not fit its configuration."""
    try:
        model.load_state_dict(state)
    except (RuntimeError, KeyError, ValueError) as error:
        text = one_line(error)[:240]
        raise GridnavError(f"{path}: the saved weights do not fit the model its configuration describes "
                           f"({text})") from None
