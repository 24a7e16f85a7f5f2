"""`gridnav validate --verify`'s checksum pass against `sha256sum` of the whole file, side by side.

    python tools/bench_verify.py [--file GRID.h5] [--megabytes 400] [--repeats 3]

Without --file it writes a grid file of random (incompressible) views of about --megabytes
into a temporary folder. Both are timed on the same file, warm in the page cache (the best of
--repeats runs each); the goal is a ratio of at least 0.8 (verify at 80% of sha256sum's speed
or better).
"""

import argparse
import hashlib
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def synthetic(folder: Path, megabytes: float) -> Path:
    """A valid grid file of random views, about ``megabytes`` large: an open square room."""
    from gridnav.data.dataset import Camera, GridWriter
    from gridnav.data.grid import build_grid

    side, views = 128, 4
    per_state = views * side * side * 3
    cells = max(1, round(megabytes * 2**20 / per_state / 4))
    width = max(1, int(np.sqrt(cells)))
    graph = build_grid(np.ones((width, max(1, cells // width)), bool))
    n = len(graph.cell)
    pose = np.column_stack([graph.cell * 0.5, graph.rotation * np.pi / 2]).astype(np.float32)
    path = folder / "bench.h5"
    rng = np.random.default_rng(0)
    with GridWriter(path, env_name="bench", source="sim", grid_step_m=0.5, cell=graph.cell, rotation=graph.rotation,
                    pose=pose, next_state=graph.next_state, camera=Camera.pinhole(side, side, 60.0, 0.3),
                    num_views=views) as writer:
        for start in range(0, n, 64):
            b = min(64, n - start)
            writer.write_views(start, rng.integers(0, 256, (b, views, side, side, 3), dtype=np.uint8),
                               np.repeat(pose[start:start + b, None], views, axis=1))
    return path


def best(seconds_of, repeats):
    return min(seconds_of() for _ in range(repeats))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--file", type=Path)
    parser.add_argument("--megabytes", type=float, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from gridnav.data.checksums import verify

    folder = Path(tempfile.mkdtemp(prefix="gridnav-bench-verify-"))
    try:
        path = args.file or synthetic(folder, args.megabytes)
        size = path.stat().st_size
        problems, unverified = verify(path)  # warms the cache, and must pass
        if problems or unverified:
            sys.exit(f"{path}: {problems or 'no checksums: ' + ', '.join(unverified)}")
        if not shutil.which("sha256sum"):
            sys.exit("sha256sum is not installed")

        def ours():
            started = time.perf_counter()
            verify(path)
            return time.perf_counter() - started

        def theirs():
            started = time.perf_counter()
            subprocess.run(["sha256sum", str(path)], check=True, stdout=subprocess.DEVNULL)
            return time.perf_counter() - started

        def hashlib_whole():
            started = time.perf_counter()
            digest = hashlib.sha256()
            with open(path, "rb") as f:
                while block := f.read(8 << 20):
                    digest.update(block)
            return time.perf_counter() - started

        def command():
            started = time.perf_counter()
            subprocess.run([sys.executable, "-m", "gridnav", "validate", "--verify", str(path)], check=True,
                           stdout=subprocess.DEVNULL)
            return time.perf_counter() - started

        a, b, c = best(ours, args.repeats), best(theirs, args.repeats), best(hashlib_whole, args.repeats)
        d = best(command, args.repeats)
        mib = size / 2**20
        print(f"file: {path} ({mib:.0f} MiB), best of {args.repeats}, warm page cache")
        print(f"{'':<34}{'seconds':>9}{'MiB/s':>9}")
        print(f"{'sha256sum (whole file)':<34}{b:>9.3f}{mib / b:>9.0f}")
        print(f"{'hashlib.sha256 (whole file)':<34}{c:>9.3f}{mib / c:>9.0f}")
        print(f"{'checksum pass of --verify':<34}{a:>9.3f}{mib / a:>9.0f}   (gridnav.data.checksums.verify)")
        print(f"{'gridnav validate --verify':<34}{d:>9.3f}{mib / d:>9.0f}   (the command: start-up, every "
              f"schema and content check, then the checksums)")
        print(f"speed ratio against sha256sum: {b / a:.2f}, against hashlib on the whole file: {c / a:.2f} "
              f"(goal >= 0.8)")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
