"""Episodes/s of ``gridnav evaluate``: one episode at a time (batch 1) against batched episodes.

    python tools/bench_evaluate.py RUN [--episodes 200] [--batch 1 64]

Evaluates the trained run ``RUN`` (any gridnav train run folder) on its training files with
each ``--batch`` size in turn, same seed and episodes, and prints the wall time, episodes/s,
forward passes (agent steps)/s and the resulting success %, side by side. Batch 1 is how
evaluation worked before episodes were stepped together.
"""

import argparse
import time
from pathlib import Path


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 64])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    from merlin.evaluate import evaluate

    print(f"evaluating {args.run} over {args.episodes} episodes (sampled actions, seed {args.seed}), one thread")
    baseline = None
    for batch in args.batch:
        started = time.perf_counter()
        report = evaluate(args.run, episodes=args.episodes, seed=args.seed, batch=batch)
        wall = time.perf_counter() - started
        steps = sum(e["episode_length"] * e["episodes"] for e in report["environments"])
        baseline = baseline or wall
        print(f"  batch {batch:3d}: {wall:7.1f} s  {args.episodes / wall:7.1f} episodes/s  {steps / wall:8.0f} agent "
              f"steps/s  success {report['overall']['success_pct']:5.1f}%  ({baseline / wall:.1f}x)")


if __name__ == "__main__":
    main()
