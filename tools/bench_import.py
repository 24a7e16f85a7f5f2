"""Photos/s of ``import-real`` end to end against a bare OpenCV loop doing the same per-image work.

    python tools/bench_import.py [--cells 50] [--shots 2] [--size 128]

A folder of ``cells x 4 rotations x shots`` JPEGs is made from the real photos in
``../shared/fixtures/real/slambook_office`` (640x480, a corner patch changed per copy so that no
two files are duplicates), with the TurtleBot3 calibration scaled to 640x480. The bare loop
reads, undistorts (maps computed once), crops and resizes each photo, one after another.
import-real does the same on ``--workers`` threads, plus hashing, integrity checks, pose
snapping, the grid, the HDF5 file and the coverage report. Best of ``--repeat`` runs each.
"""

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

FIXTURES = Path(__file__).resolve().parents[2] / "shared/fixtures/real"


def make_folder(folder: Path, cells: int, shots: int) -> list[Path]:
    photos = [cv2.imread(str(p)) for p in sorted((FIXTURES / "slambook_office").glob("*.png"))]
    paths = []
    n = 0
    for c in range(cells):
        for r in range(4):
            for k in range(shots):
                image = photos[n % len(photos)].copy()
                image[:16, :16] = (n % 256, n // 256 % 256, 7)
                path = folder / f"{c}_0_{r * 90}_{k}.jpg"
                cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 90])
                paths.append(path)
                n += 1
    return paths


def scaled_calibration(path: Path):
    data = yaml.safe_load((FIXTURES / "turtlebot3_camerav2_320x240.yaml").read_text())
    data["image_width"], data["image_height"] = 640, 480
    for key, columns in (("camera_matrix", 3), ("projection_matrix", 4)):
        m = np.array(data[key]["data"]).reshape(3, columns)
        m[:2, :3] *= 2
        data[key]["data"] = m.ravel().tolist()
    path.write_text(yaml.safe_dump(data))
    return path


def bare_loop(paths, calibration_path, size):
    from gridnav.real.calibration import ImageTransform, load_calibration

    transform = ImageTransform((640, 480), (size, size), load_calibration(calibration_path))
    start = time.perf_counter()
    for path in paths:
        transform(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB))
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cells", type=int, default=50)
    parser.add_argument("--shots", type=int, default=2)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from gridnav.real.importer import ImportConfig, import_real

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "photos"
        folder.mkdir()
        paths = make_folder(folder, args.cells, args.shots)
        calibration = scaled_calibration(Path(tmp) / "camera.yaml")
        bare, ours = float("inf"), float("inf")
        for _ in range(args.repeat):
            bare = min(bare, bare_loop(paths, calibration, args.size))
            config = ImportConfig(folder=str(folder), output=str(Path(tmp) / "out.h5"), grid_step=0.5,
                                  pattern="{x}_{y}_{yaw}_{k}.jpg", calibration=str(calibration), width=args.size,
                                  height=args.size, workers=args.workers)
            start = time.perf_counter()
            report = import_real(config, echo=lambda *_: None)
            ours = min(ours, time.perf_counter() - start)
        assert report["photos_used"] == len(paths), report["rejected"][:3]
    n = len(paths)
    print(f"{n} JPEGs of 640x480 -> {args.size}x{args.size}, undistorted; best of {args.repeat}; "
          f"OpenCV {cv2.__version__} with {cv2.getNumThreads()} threads")
    print(f"  bare OpenCV loop (read, undistort, crop, resize)   {n / bare:7.0f} photos/s")
    print(f"  import-real end to end, {args.workers} workers               {n / ours:7.0f} photos/s   "
          f"ratio {bare / ours:.2f}")


if __name__ == "__main__":
    main()
