"""The imported-interior example end to end (results/interiors/README.md): import a furnished
room from the public test meshes, render it with segmentation and randomised appearance, train
MERLIN on it (3 seeds) and evaluate the frozen weights on appearances seen and unseen.

    python tools/interiors_example.py [--steps 1500000] [--seeds 0 1 2]

Resumable: the scene folder and the grid files (``runs/interiors/``) are made once (each command
and its output appended to ``results/interiors/commands.txt``), a run that
finished is reused and a stopped one resumed from its checkpoint (``merlin.runs``), and
evaluations are kept beside their runs. Writes ``results/interiors/example.json`` (every
figure) and ``example.md`` (its tables), the previews, and ``drive/``: the first seed's policy
driven in the live MuJoCo scene (continuous motion with actuation error, the plain appearance).

Fixed before the runs: the measure is the frozen weights' sampled success (and SPL) over 1000
episodes (a random start and target each, evaluation seed 0) on each appearance:

- ``train``: the training file itself (its views, as the agent saw them), added after seed 0's
  first evaluation, to tell a gap to new draws from the gap between the training episodes'
  rolling success and a frozen evaluation;
- ``train_pool``: the train pool's textures and the same distributions, other draws (render
  seed 1): the training distribution, views never seen;
- ``test_pool``: the test pool's textures (disjoint), render seed 1;
- ``plain``: no randomisation (the scene's own appearance), render seed 1.

The test: Welch's two-sided t-test over the seeds' success, train_pool against test_pool and
train_pool against plain (and, added with ``train``, train against train_pool); a difference is
called one only where p < 0.05.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WORK = ROOT / "runs" / "interiors"
OUT = ROOT / "results" / "interiors"
SCENE = WORK / "scene" / "furnished_room.xml"
RENDER = ["--size", "48x48", "--samples", "5", "--noise", "gaussian", "--noise-ratio", "0.1", "--segmentation",
          "--no-progress"]
STEP = ["--grid-step", "1.0"]  # the imported room's: 356 states, about the size of a bundled room's grid
RANDOM = ["--randomize", "lights,materials,textures"]
#: name -> (render options, what it is)
FILES = {
    "train": (RANDOM + ["--randomize-pool", "train", "--seed", "0"], "training: train pool, seed 0"),
    "train_pool": (RANDOM + ["--randomize-pool", "train", "--seed", "1"], "train pool, other draws (seed 1)"),
    "test_pool": (RANDOM + ["--randomize-pool", "test", "--seed", "1"], "test pool: unseen textures (seed 1)"),
    "plain": (["--seed", "1"], "no randomisation (seed 1)"),
}
EVALUATIONS = ("train", "train_pool", "test_pool", "plain")


def gridnav(*args, log):
    """Run a gridnav command from the repository root (paths given relative to it, so that its
    outputs and reports name no folder of this machine), its output echoed and kept for the log."""
    command = ["gridnav", *(_shown(str(a)) for a in args)]  # paths relative to the root: no home folders recorded
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    printed = (result.stdout + result.stderr).strip()
    log.append({"command": " ".join(command), "output": printed})
    print(f"$ {log[-1]['command']}\n{printed}", flush=True)
    with open(OUT / "commands.txt", "a") as record:  # every command any invocation ran, with its output
        record.write(f"$ {log[-1]['command']}\n{printed}\n")
    if result.returncode:
        sys.exit(f"failed: {log[-1]['command']}")


def _shown(arg: str) -> str:
    return str(Path(arg).relative_to(ROOT)) if arg.startswith(str(ROOT)) else arg


def make_data(log):
    if not SCENE.is_file():
        gridnav("import-mesh", OUT / "furnished_room.toml", "-o", SCENE.parent, "--classes", OUT / "classes.toml",
                log=log)
    for name, (options, _) in FILES.items():
        path = WORK / f"{name}.h5"
        if not path.is_file():
            gridnav("render-scene", SCENE, "-o", path, *RENDER, *STEP, *options, log=log)
        gridnav("validate", path, log=log)
    gridnav("preview", WORK / "train.h5", "-o", OUT / "train_preview.png", "--views", "5", log=log)
    gridnav("preview", WORK / "train.h5", "-o", OUT / "train_preview_classes.png", "--views", "5", "--overlay", "class",
            log=log)
    gridnav("preview", WORK / "test_pool.h5", "-o", OUT / "test_pool_preview.png", "--views", "5", log=log)
    gridnav("preview", WORK / "plain.h5", "-o", OUT / "plain_preview.png", "--views", "5", log=log)
    kitchen = WORK / "kitchen.h5"
    if not kitchen.is_file():  # a bundled room beside it: the same options but its own grid step (0.5 m)
        gridnav("render-scene", ROOT / "scenes" / "kitchen.xml", "-o", kitchen, *RENDER, "--seed", "0", log=log)
    gridnav("preview", kitchen, "-o", OUT / "kitchen_preview.png", "--views", "5", "--overlay", "class", log=log)


def train_and_evaluate(seeds, steps):
    from merlin.config import config_with_options
    from merlin.runs import evaluate_or_reuse, train_or_reuse

    results = {}
    for seed in seeds:
        config = config_with_options(ROOT / "configs" / "random-targets.toml", {
            "data": [str(WORK / "train.h5")], "seed": seed, "steps": steps, "stop_at_convergence": True})
        run = OUT / "runs" / f"seed{seed}"
        summary = train_or_reuse(run, config, "merlin on the imported room")
        evaluations = {name: evaluate_or_reuse(run, [str(WORK / f"{name}.h5")], episodes=1000, seed=0)["overall"]
                       for name in EVALUATIONS}
        results[seed] = {"steps": summary["steps"], "updates": summary["updates"],
                         "converged_step": (summary.get("converged") or {}).get("step"),
                         "rolling_success": summary["rolling_success"][0], "evaluations": evaluations}
        print(f"seed {seed}: {json.dumps(results[seed])}", flush=True)
    return results


def _table(header, rows):
    """merlin.report.markdown of rows given as lists in the header's order."""
    from merlin.report import markdown

    return markdown(header, [dict(zip(header, row)) for row in rows])


def report(results, log):
    from scipy import stats

    from merlin.report import mean_ci, mean_ci_text

    seeds = sorted(results)
    rows, summary = [], {}
    for name in EVALUATIONS:
        success = [results[s]["evaluations"][name]["success_pct"] for s in seeds]
        spl = [results[s]["evaluations"][name]["spl"] for s in seeds]
        summary[name] = {"success_pct": mean_ci(success), "spl": mean_ci(spl), "per_seed_success_pct": success}
        rows.append([f"`{name}`", FILES[name][1], mean_ci_text(summary[name]["success_pct"]),
                     mean_ci_text(summary[name]["spl"], 3), ", ".join(f"{v:.1f}" for v in success)])
    tests = {}
    for first, other in (("train_pool", "test_pool"), ("train_pool", "plain"), ("train", "train_pool")):
        a, b = summary[first]["per_seed_success_pct"], summary[other]["per_seed_success_pct"]
        t = stats.ttest_ind(a, b, equal_var=False)
        tests[f"{first} vs {other}"] = {"welch_t": float(t.statistic), "p": float(t.pvalue),
                                           "difference_pct": sum(a) / len(a) - sum(b) / len(b)}
    training = [[str(s), f"{results[s]['steps']:,}", f"{results[s]['updates']:,}",
                 f"{results[s]['converged_step']:,}" if results[s]["converged_step"] else "not converged",
                 f"{100 * results[s]['rolling_success']:.0f}"] for s in seeds]
    payload = {"seeds": seeds, "runs": {str(s): results[s] for s in seeds}, "summary": summary, "tests": tests,
               "files": {name: FILES[name][1] for name in FILES}, "commands": log}
    (OUT / "example.json").write_text(json.dumps(payload, indent=1))
    text = ("Written by `python tools/interiors_example.py` from `example.json`.\n\n"
            + _table(["seed", "env steps", "updates", "converged at (training criterion)",
                        "training episodes' rolling success at the end %"], training)
            + "\n\nFrozen weights, 1000 sampled episodes each (mean ± 95% CI over the seeds):\n\n"
            + _table(["evaluated on", "appearance", "success %", "SPL", "success % per seed"], rows)
            + "\n\nWelch's two-sided t-test over the seeds' success:\n\n"
            + _table(["comparison", "difference (points)", "t", "p"],
                       [[k, f"{v['difference_pct']:+.1f}", f"{v['welch_t']:.2f}", f"{v['p']:.3f}"]
                        for k, v in tests.items()]) + "\n")
    (OUT / "example.md").write_text(text)
    print(text)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_500_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args()
    WORK.mkdir(parents=True, exist_ok=True)
    log = []
    make_data(log)
    results = train_and_evaluate(args.seeds, args.steps)
    drive = OUT / "drive"
    if not (drive / "drive.json").is_file():  # the first seed's policy driven in the live scene, as the paper's robot
        gridnav("drive", OUT / "runs" / f"seed{args.seeds[0]}", "--scene", SCENE, "--out", drive, "--episodes", "20",
                "--drift", "0,1", log=log)
    report(results, log)


if __name__ == "__main__":
    main()
