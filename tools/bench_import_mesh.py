"""Import time of interiors with ``gridnav import-mesh``, and the render throughput of an
imported room against a bare ``mujoco.Renderer`` loop and against a bundled room, in one run.

    python tools/bench_import_mesh.py [--size 64] [--samples 1] [--repeat 2]

Imports the fixture interiors of ../shared/fixtures/meshes (a glTF room, the composed scene
file ``results/interiors/furnished_room.toml``: that room with a textured chair and box and an
OBJ bottle, a Habitat scene instance) in this process,
best of three after one warm-up (trimesh's and MuJoCo's imports left out), then runs
``tools/bench_render.py`` on the imported room and on the bundled ``scenes/kitchen.xml`` at
the same size and views per state: render-scene against the bare loop over the same poses;
last, render-scene on the imported furnished room with and without ``--segmentation`` and
``--randomize lights,materials,textures`` (one worker, best of ``--repeat``).
"""

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MESHES = ROOT.parent / "shared" / "fixtures" / "meshes"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--samples", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args()
    if not MESHES.is_dir():
        raise SystemExit(f"no mesh fixtures at {MESHES}")
    from gridnav.sim.import_mesh import ImportMeshConfig, import_mesh

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        inputs = {"simple_room.glb": MESHES / "habitat-sim" / "simple_room.glb",
                  "results/interiors/furnished_room.toml": ROOT / "results" / "interiors" / "furnished_room.toml",
                  "Habitat dataset_test_scene": MESHES / "habitat-sim" / "dataset_0" / "scenes" /
                  "dataset_test_scene.scene_instance.json"}
        print(f"{'input':<38}{'parts':>6}{'triangles':>11}{'boxes':>7}{'floor m²':>10}{'import s':>10}")
        room = furnished = None
        for index, (label, source) in enumerate(inputs.items()):
            times = []
            for attempt in range(4):  # one warm-up, then the best of three
                out = tmp / f"scene{index}_{attempt}"
                start = time.perf_counter()
                result = import_mesh(ImportMeshConfig(input=str(source), output=str(out)), echo=lambda line: None)
                times.append(time.perf_counter() - start)
            room = room or out / result["scene"]
            furnished = out / result["scene"] if index == 1 else furnished
            print(f"{label:<38}{result['parts']:>6}{result['triangles']:>11,}{result['collision_boxes']:>7}"
                  f"{result['floor_m2']:>10.1f}{min(times[1:]):>10.3f}")
        for scene in (room, ROOT / "scenes" / "kitchen.xml"):
            print(f"\nrendering {scene.name} ({'imported' if scene == room else 'bundled'}):", flush=True)
            subprocess.run([sys.executable, str(ROOT / "tools" / "bench_render.py"), "--scene", str(scene),
                            "--size", str(args.size), "--samples", str(args.samples), "--repeat",
                            str(args.repeat), "--single-thread-only"], check=True)
        print(f"\nrender-scene {furnished.name} (imported, textured), {args.size}x{args.size}, {args.samples} view(s) "
              f"a state, 1 worker:")
        baseline = None
        for label, options in (("plain", []), ("--segmentation", ["--segmentation"]),
                               ("--randomize lights,materials,textures", ["--randomize", "lights,materials,textures"]),
                               ("both", ["--segmentation", "--randomize", "lights,materials,textures"])):
            rate = max(_views_per_s(furnished, tmp / f"{attempt}.h5", args, options) for attempt in range(args.repeat))
            baseline = baseline or rate
            print(f"  {label:<40}{rate:>7.0f} views/s   {rate / baseline:.2f}x plain", flush=True)


def _views_per_s(scene, out, args, options) -> float:
    """render-scene's own views/s figure for ``scene`` with ``options`` (the file removed after)."""
    size = f"{args.size}x{args.size}"
    result = subprocess.run(["gridnav", "render-scene", str(scene), "-o", str(out), "--size", size,
                             "--samples", str(args.samples), "--workers", "1", "--no-progress", *options],
                            capture_output=True, text=True, check=True)
    out.unlink()
    return float(re.search(r"\((\d+) views/s", result.stdout)[1])


if __name__ == "__main__":
    main()
