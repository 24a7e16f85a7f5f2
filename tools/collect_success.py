"""Success of a run's frozen weights on the trainer's own rollout code (``merlin.a3c.collect``).

    python tools/collect_success.py RUN [--env 0] [--episodes 600] [--seed 5]

The episodes are stepped exactly as a training worker steps them (16 lockstep slots, the same
environment class, sampled actions), but no update is made: the weights are the checkpoint's
throughout. Beside ``gridnav evaluate``'s figure for the same environment, this tells whether
a gap between training-episode success and evaluated success comes from the evaluator or
from the learning that happens during the training episodes.
"""

import argparse
from pathlib import Path


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path)
    parser.add_argument("--env", type=int, default=0, help="environment (position in the run's training files)")
    parser.add_argument("--episodes", type=int, default=600)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    import numpy as np
    import torch

    from gridnav.env import GridNavEnv, load_environments
    from merlin.a3c import Episodes, Rollout, collect
    from merlin.evaluate import load_run

    config, model, step = load_run(args.run)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)  # the sampled actions
    environments = load_environments(config.data, config.image_size, config.targets)
    slots = [GridNavEnv(environments=environments, max_steps=config.max_steps, rewards=config.rewards())
             for _ in range(config.envs_per_worker)]
    episodes = Episodes(slots, [args.env], np.random.default_rng(args.seed))
    rollout = Rollout(config.t_max, len(slots), episodes.observations[0]["current"].shape)
    done = []
    while len(done) < args.episodes:
        done += [result for _, result in collect(model, episodes, rollout, environments, False)]
    done = done[:args.episodes]
    success = np.mean([d["success"] for d in done])
    length = np.mean([d["length"] for d in done])
    print(f"{args.run} after {step} steps, {environments[args.env].name}: {len(done)} episodes of the trainer's "
          f"rollout code with frozen weights: success {100 * success:.1f}%, mean length {length:.1f}")


if __name__ == "__main__":
    main()
