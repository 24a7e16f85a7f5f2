"""Measure the storage choices of observations/rgb: file size, write time, random-read speed.

Views are crops of real photos (``../shared/fixtures/real/slambook_office`` by default),
shifted a little per view like noisy samples and resized to the image size, so the
compression figures are those of real camera images. Each layout stores the same
(N, K, H, W, 3) array; a random read fetches all K views of one random state.

    python tools/bench_storage.py [--states 300] [--views 5] [--size 128]
"""

import argparse
import time
from pathlib import Path

import cv2
import h5py
import numpy as np

LAYOUTS = {
    "per state, no compression": dict(per_view=False),
    "per state, Fletcher-32": dict(per_view=False, fletcher32=True),  # what gridnav writes
    "per state, lzf": dict(per_view=False, compression="lzf"),
    "per state, gzip 1": dict(per_view=False, compression="gzip", compression_opts=1),
    "per state, gzip 4": dict(per_view=False, compression="gzip", compression_opts=4),
    "per state, gzip 9": dict(per_view=False, compression="gzip", compression_opts=9),
    "per view, gzip 1": dict(per_view=True, compression="gzip", compression_opts=1),
}


def make_views(photos: Path, n: int, k: int, size: int, seed: int) -> np.ndarray:
    images = [cv2.cvtColor(cv2.imread(str(p)), cv2.COLOR_BGR2RGB) for p in sorted(photos.glob("*.png"))]
    if not images:
        raise SystemExit(f"{photos}: no PNG photos found (pass --photos DIR)")
    rng = np.random.default_rng(seed)
    out = np.empty((n, k, size, size, 3), dtype=np.uint8)
    for i in range(n):
        image = images[i % len(images)]
        h, w = image.shape[:2]
        side = int(min(h, w) * rng.uniform(0.5, 0.8))
        y0, x0 = rng.integers(0, h - side), rng.integers(0, w - side)
        for j in range(k):
            dy, dx = rng.integers(-8, 9, 2) * (j > 0)
            y, x = np.clip(y0 + dy, 0, h - side), np.clip(x0 + dx, 0, w - side)
            out[i, j] = cv2.resize(image[y:y + side, x:x + side], (size, size), interpolation=cv2.INTER_AREA)
    return out


def measure(path: Path, views: np.ndarray, per_view: bool, reads: int, seed: int, **options):
    n, _k = views.shape[:2]
    chunks = (1, 1) + views.shape[2:] if per_view else (1,) + views.shape[1:]
    start = time.perf_counter()
    with h5py.File(path, "w") as f:
        f.create_dataset("rgb", data=views, chunks=chunks, **options)
    write_s = time.perf_counter() - start
    order = np.random.default_rng(seed).integers(0, n, reads)
    with h5py.File(path, "r") as f:
        dset = f["rgb"]
        start = time.perf_counter()
        for i in order:
            dset[int(i)]
        read_s = time.perf_counter() - start
    return path.stat().st_size, write_s, reads / read_s


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--photos", type=Path,
                        default=Path(__file__).resolve().parents[2] / "shared/fixtures/real/slambook_office")
    parser.add_argument("--states", type=int, default=300)
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--reads", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("/tmp"))
    args = parser.parse_args()
    views = make_views(args.photos, args.states, args.views, args.size, args.seed)
    raw = views.nbytes
    print(f"{args.states} states x {args.views} views of {args.size}x{args.size} RGB = {raw / 2**20:.1f} MiB raw; "
          f"{args.reads} random one-state reads (page cache warm)")
    print(f"{'layout':<28} {'file MiB':>9} {'ratio':>6} {'write s':>8} {'states/s':>9}")
    for name, options in LAYOUTS.items():
        path = args.out / "gridnav_bench_storage.h5"
        size, write_s, rate = measure(path, views, reads=args.reads, seed=args.seed, **options)
        path.unlink()
        print(f"{name:<28} {size / 2**20:9.1f} {raw / size:6.2f} {write_s:8.2f} {rate:9.0f}")


if __name__ == "__main__":
    main()
