"""Latency of one decision of ``merlin.policy.Policy.act`` (batch 1, one CPU thread).

    python tools/bench_policy.py [RUN] [--image-size 64] [--rooms 4] [--calls 500]

With RUN, the run's policy; without, an untrained MERLIN of the given input size and rooms
(latency does not depend on the weights). Camera images are 320x240 (a TurtleBot3 camera),
so the crop and resize are included; the target stays the same, as on a robot, so its
encoding is reused. Prints the median and the 90th percentile per decision, beside the
5 ms goal, and the same without the crop and resize (images already at the input size).
"""

import argparse
import statistics
import time
from pathlib import Path


def measure(policy, current, target, calls: int) -> list[float]:
    policy.act(current, target)  # warm-up, and the target's encoding
    times = []
    for _ in range(calls):
        started = time.perf_counter()
        policy.act(current, target)
        times.append(1000 * (time.perf_counter() - started))
    return times


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, nargs="?")
    parser.add_argument("--image-size", type=int, default=64)
    parser.add_argument("--rooms", type=int, default=4)
    parser.add_argument("--calls", type=int, default=500)
    args = parser.parse_args()
    import numpy as np

    from merlin.config import TrainConfig
    from merlin.models import build_model
    from merlin.policy import Policy

    if args.run:
        policy = Policy.load(args.run)
        what = f"{args.run} ({policy.config.model}, {policy.size}x{policy.size})"
    else:
        config = TrainConfig(data=[f"room{i}.h5" for i in range(args.rooms)], image_size=args.image_size)
        policy = Policy(build_model(config, args.rooms), config)
        what = f"untrained MERLIN, {args.rooms} experts, {args.image_size}x{args.image_size}"
    rng = np.random.default_rng(0)
    camera = [rng.integers(0, 256, (240, 320, 3), dtype=np.uint8) for _ in range(2)]
    ready = [rng.integers(0, 256, (policy.size, policy.size, 3), dtype=np.uint8) for _ in range(2)]
    print(f"Policy.act, batch 1, one thread: {what}, {args.calls} calls")
    for label, (current, target) in (("320x240 camera images", camera), (f"{policy.size}x{policy.size} images", ready)):
        times = sorted(measure(policy, current, target, args.calls))
        print(f"  {label:24s} median {statistics.median(times):6.2f} ms   p90 {times[int(0.9 * len(times))]:6.2f} ms"
              f"   (goal: under 5 ms)")


if __name__ == "__main__":
    main()
