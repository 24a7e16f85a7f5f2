"""End-to-end views/s of ``render-scene`` against a bare ``mujoco.Renderer`` loop, in one run.

    python tools/bench_render.py [--scene scenes/kitchen.xml] [--size 128] [--samples 5]

The bare loop renders exactly the poses render-scene renders (the same plan, seed and
render settings: shadows off, no multisampling) and does nothing else. render-scene's
time is the whole library call: free space, grid, shortest paths, rendering and HDF5
writing. The three runs alternate ``--repeat`` times in one fresh process, and the ratios
are taken within each round, since software GL timings drift between runs on a shared
machine. Then again with ``LP_NUM_THREADS=1``: Mesa's llvmpipe rasterises on all cores by
default, so one worker already uses both; render-scene's worker processes each use one GL
thread.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

MEASURE = r"""
import json, os, sys, tempfile, time
os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, {tools!r})
from bench_render import bare_loop
from gridnav.sim.render_scene import RenderConfig, plan_scene, render_scene
runs = []
with tempfile.TemporaryDirectory() as tmp:
    def config(workers):
        return RenderConfig(scene={scene!r}, output=tmp + "/out.h5", width={size}, height={size},
                            samples={samples}, gl=os.environ["MUJOCO_GL"], workers=workers, shadows={shadows})
    plan = plan_scene(config(1), os.environ["MUJOCO_GL"])
    for _ in range({repeat}):
        run = {{"bare": bare_loop({scene!r}, plan.view_pose, {size}, config(1).fovy, plan.camera_height_m,
                                 {shadows})}}
        for workers in (1, 2):
            start = time.perf_counter()
            render_scene(config(workers), progress=False, echo=lambda *_: None)
            run[workers] = time.perf_counter() - start
        runs.append(run)
print(json.dumps({{"views": int(plan.view_pose.shape[0] * plan.view_pose.shape[1]), "states": plan.num_states,
                   "runs": runs}}))
"""


def bare_loop(scene, view_pose, size, fovy, height_m, shadows=False):
    """Seconds to render every pose with a plain mujoco.Renderer loop (as a user would write it)."""
    import time

    import mujoco

    model = mujoco.MjModel.from_xml_path(str(scene))
    model.vis.global_.fovy = fovy
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size)
    model.vis.global_.offheight = max(model.vis.global_.offheight, size)
    model.vis.quality.shadowsize = 256 if shadows else 0
    model.vis.quality.offsamples = 0
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    camera.distance, camera.elevation = 1e-3, 0.0
    start = time.perf_counter()
    with mujoco.Renderer(model, size, size) as renderer:
        for x, y, yaw in view_pose.reshape(-1, 3):
            camera.lookat[:] = (x, y, height_m)
            camera.azimuth = float(yaw) * 57.29577951308232
            renderer.update_scene(data, camera)
            renderer.render()
    return time.perf_counter() - start


def measure(args, threads=None):
    """Interleaved runs (bare loop, 1 worker, 2 workers) in a fresh process."""
    env = dict(os.environ)
    if threads:
        env["LP_NUM_THREADS"] = str(threads)
    code = MEASURE.format(tools=str(Path(__file__).resolve().parent), scene=str(args.scene), size=args.size,
                          samples=args.samples, repeat=args.repeat, shadows=args.shadows)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", type=Path, default=Path(__file__).resolve().parents[1] / "scenes/kitchen.xml")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--samples", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=3, help="interleaved rounds of the three runs")
    parser.add_argument("--shadows", action="store_true", help="render with render-scene's 256 shadow map")
    parser.add_argument("--single-thread-only", action="store_true", help="only the LP_NUM_THREADS=1 block")
    args = parser.parse_args()
    print(f"{args.scene.name}, {args.size}x{args.size}, {args.samples} views per state, "
          f"shadows {'256' if args.shadows else 'off'}, "
          f"GL {os.environ.get('MUJOCO_GL', 'egl')}, {os.cpu_count()} CPUs; {args.repeat} interleaved rounds, "
          f"rates are medians, ratios medians of each round's ratio")
    blocks = ((None, "llvmpipe threads: default"), (1, "LP_NUM_THREADS=1 (one GL thread a process)"))
    for threads, label in blocks[1:] if args.single_thread_only else blocks:
        result = measure(args, threads)
        views, runs = result["views"], result["runs"]

        def median(values):
            return float(np.median(values))

        bare = median([views / r["bare"] for r in runs])
        one = median([views / r["1"] for r in runs])
        two = median([views / r["2"] for r in runs])
        print(f"{label}: {result['states']} states, {views} views")
        print(f"  bare mujoco.Renderer loop     {bare:7.0f} views/s")
        versus_bare, versus_one = median([r["bare"] / r["1"] for r in runs]), median([r["1"] / r["2"] for r in runs])
        print(f"  render-scene, 1 worker        {one:7.0f} views/s   {versus_bare:.2f}x bare")
        print(f"  render-scene, 2 workers       {two:7.0f} views/s   {versus_one:.2f}x one worker")


if __name__ == "__main__":
    main()
