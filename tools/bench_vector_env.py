"""GridVectorEnv's env steps/s at B = 1, 64 and 1024 against a loop over GridNavEnv, side by side.

    python tools/bench_vector_env.py [--device cpu|cuda|auto] [--seconds 2] [--threads 1] [FILES...]

Default files: the four bundled rooms in data/ (`gridnav data`), views resized to 48x48 as
the trainer's default. Random actions; every step returns both views of every episode.
"""

import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROOMS = ("kitchen", "living_room", "bathroom", "tiny_bathroom")


def rate(step, seconds: float) -> float:
    """Env steps/s of ``step()`` (which returns the number of env steps it made), run for about ``seconds``."""
    step()  # warm-up
    done, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        done += step()
    return done / (time.perf_counter() - started)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--image-size", type=int, default=48)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (the trainer's workers use 1)")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(args.threads)

    from gridnav.env import GridNavEnv, GridVectorEnv, load_environments

    files = args.files or [ROOT / "data" / f"{room}.h5" for room in ROOMS]
    environments = load_environments(files, image_size=args.image_size)
    rng = np.random.default_rng(0)
    single = GridNavEnv(environments=environments)
    single.reset(seed=0)

    def one():
        _, _, term, trunc, _ = single.step(int(rng.integers(4)))
        if term or trunc:
            single.reset()
        return 1

    loop = [GridNavEnv(environments=environments) for _ in range(64)]
    for j, env in enumerate(loop):
        env.reset(seed=j)

    def looped():
        for env in loop:
            _, _, term, trunc, _ = env.step(int(rng.integers(4)))
            if term or trunc:
                env.reset()
        return len(loop)

    rows = [("GridNavEnv, one", 1, rate(one, args.seconds)),
            ("GridNavEnv, a loop over 64", 64, rate(looped, args.seconds))]
    for b in (1, 64, 1024):
        vec = GridVectorEnv(environments=environments, num_envs=b, device=args.device)
        vec.reset(seed=0)
        generator = torch.Generator(device=vec.device).manual_seed(0)

        def stepped(vec=vec, b=b, generator=generator):
            vec.step(torch.randint(0, 4, (b,), generator=generator, device=vec.device))
            if vec.device.type == "cuda":
                torch.cuda.synchronize()
            return b

        rows.append((f"GridVectorEnv, B = {b}", b, rate(stepped, args.seconds)))
    device = GridVectorEnv(environments=environments, num_envs=1, device=args.device).device
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    print(f"{len(files)} files, views {args.image_size}x{args.image_size}; device {device} ({name})")
    print(f"{'':<30}{'episodes':>9}{'env steps/s':>14}{'vs the loop':>13}")
    base = rows[1][2]
    for what, b, steps in rows:
        print(f"{what:<30}{b:>9}{steps:>14,.0f}{steps / base:>12.1f}x")


if __name__ == "__main__":
    main()
