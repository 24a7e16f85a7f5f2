"""An A3C worker's three costly calls, timed with the memory layouts, compilers and optimiser
kernels PyTorch offers on the CPU, side by side in one run.

    python tools/bench_kernels.py [--rounds 7] [--repeats 20] [--threads 1]

The calls, at the sizes of the trainer's defaults (MERLIN at 48x48 with the next-best-action
head, four rooms, 16 episodes in lockstep, t_max 5; random uint8 views made into tensors by
``merlin.models.images`` as the rollouts make them, as only the shapes and layouts matter):

- **act**: one acting forward pass over 16 current views with the episodes' target codes
  (no gradients, policy and value only), five of them a rollout;
- **learn**: the loss of one rollout (``merlin.learner.actor_critic_loss`` over 80 current
  views and 16 targets, each encoded once) and its backward pass;
- **step**: the shared RMSprop's update of the 3.9M parameters.

Variants: NCHW weights (eager; the views' tensors are NHWC in memory, as ``images`` permutes
uint8 (B, S, S, 3) arrays: the trainer before ``dbd8ec5``); ``channels_last`` (the
convolutions' weights in NHWC too, which oneDNN's convolutions prefer: the trainer's on the
CPU since); ``torch.compile``
of the feature extractor and of the whole model (inductor, compiled before timing); and
the optimisers' ``foreach`` kernels (the trainer's before ``dbd8ec5``), their per-parameter
loop (``foreach=False``: RMSprop's on the CPU since) and Adam's fused kernel (the trainer's
Adam since). Each round times every variant once
(``--repeats`` calls after 3 of warm-up), in turn, so that a slow moment of the machine
hits all of them; the figures are the medians over ``--rounds``. On ``--threads`` torch
threads (1: as each A3C worker runs).
"""

import argparse
import statistics
import time

import numpy as np

VARIANTS = ("NCHW weights", "channels_last", "torch.compile(extractor)", "torch.compile(model)")


def timed(function, repeats: int) -> float:
    """Milliseconds per call of ``function`` over ``repeats`` calls, after 3 of warm-up."""
    for _ in range(3):
        function()
    start = time.perf_counter()
    for _ in range(repeats):
        function()
    return 1000 * (time.perf_counter() - start) / repeats


def calls(variant: str, seed: int = 0) -> dict:
    """The act and learn calls of one variant, on a fresh model and fixed random inputs."""
    import torch

    from merlin.config import TrainConfig
    from merlin.learner import actor_critic_loss
    from merlin.models import build_model, images

    torch.manual_seed(seed)
    config = TrainConfig(image_size=48, aux_actions=1.0, imitation=1.0)
    model = build_model(config, 4)
    rng = np.random.default_rng(seed)
    current, targets = (images(rng.integers(256, size=(n, 48, 48, 3), dtype=np.uint8)) for n in (80, 16))
    if variant == "channels_last":
        model = model.to(memory_format=torch.channels_last)
    elif variant == "torch.compile(extractor)":
        model.extractor = torch.compile(model.extractor)
    forward = torch.compile(model) if variant == "torch.compile(model)" else model
    index, rooms = torch.arange(80) % 16, torch.arange(80) % 4
    actions, returns = torch.randint(4, (80,)), torch.rand(80)
    optimal = torch.nn.functional.one_hot(torch.randint(4, (80,)), 4).bool()

    def act():
        with torch.no_grad():
            codes = model.encode_target(targets)
            forward(current[:16], env_index=rooms[:16], target_code=codes, act_only=True)

    def learn():
        loss, _ = actor_critic_loss(forward, config, current, targets, actions, rooms, returns, optimal, index)
        model.zero_grad(set_to_none=False)
        loss.backward()

    return {"act": act, "learn": learn, "model": model}


def optimiser_steps(kind: str, **options):
    """The step of a shared optimiser (``rmsprop`` or ``adam``, built with ``options``) over a
    fresh model with gradients in place, its statistics in shared memory as A3C's are."""
    import torch

    from merlin.config import TrainConfig
    from merlin.learner import SharedAdam, SharedRMSprop
    from merlin.models import build_model

    config = TrainConfig(image_size=48, aux_actions=1.0)
    model = build_model(config, 4)
    for p in model.parameters():
        p.grad = torch.randn_like(p)
    if kind == "rmsprop":
        optimizer = SharedRMSprop(model.parameters(), lr=config.lr, alpha=config.rmsprop_alpha,
                                  eps=config.rmsprop_eps, **options)
    else:
        optimizer = SharedAdam(model.parameters(), lr=config.lr, **options)
    optimizer.init_shared_state()
    return optimizer.step


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    variants = {name: calls(name) for name in VARIANTS}
    steps = {"RMSprop foreach": optimiser_steps("rmsprop", foreach=True),
             "RMSprop per-parameter loop": optimiser_steps("rmsprop", foreach=False),
             "Adam foreach": optimiser_steps("adam", foreach=True),
             "Adam per-parameter loop": optimiser_steps("adam", foreach=False),
             "Adam fused": optimiser_steps("adam", fused=True)}
    for c in variants.values():  # compile (and warm) everything before any timing
        c["act"](), c["learn"]()
    times = {(name, call): [] for name in VARIANTS for call in ("act", "learn")}
    times |= {(name, "step"): [] for name in steps}
    for _ in range(args.rounds):
        for name, c in variants.items():
            for call in ("act", "learn"):
                times[(name, call)].append(timed(c[call], args.repeats))
        for name, step in steps.items():
            times[(name, "step")].append(timed(step, args.repeats))
    median = {key: statistics.median(values) for key, values in times.items()}
    print(f"an A3C worker's calls on {args.threads} torch thread(s), median ms over {args.rounds} rounds of "
          f"{args.repeats} calls (torch {torch.__version__})")
    print(f"  {'variant':34s} {'act (16 views)':>15s} {'learn (80 + 16)':>16s} {'a rollout: 5 act + learn':>25s}")
    print(f"  {'':34s} {'ms':>15s} {'ms':>16s} {'ms (against the first)':>25s}")
    base = 5 * median[(VARIANTS[0], "act")] + median[(VARIANTS[0], "learn")]
    for name in VARIANTS:
        rollout = 5 * median[(name, "act")] + median[(name, "learn")]
        print(f"  {name:34s} {median[(name, 'act')]:15.2f} {median[(name, 'learn')]:16.2f} "
              f"{rollout:14.1f} ({rollout / base:5.2f}x)")
    for name in steps:
        first = median[(name.split()[0] + " foreach", "step")]
        print(f"  {name:34s} optimiser step {median[(name, 'step')]:7.2f} ms ({median[(name, 'step')] / first:5.2f}x)")


if __name__ == "__main__":
    main()
