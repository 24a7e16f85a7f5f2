"""``gridnav experiment noise``: success against uniform position noise, as in the paper's
Figure 4: each scene rendered at several noise ratios ρ, each label's runs (its seeds)
evaluated on the renders, mean ± 95% CI per label and ρ (``noise.md``, ``.csv``, ``.json``,
``noise.png``)."""

import csv
import json
import math
from pathlib import Path

from gridnav.data.dataset import GridFile
from gridnav.errors import GridnavError
from gridnav.outputs import atomic_output, atomic_outputs, check_output_folder, file_sha256, output_folder
from gridnav.sim.bundled import rendered
from gridnav.sim.config import RenderConfig

from .checkpoint import load_checkpoint
from .config import saved_config
from .evaluate import locate_data
from .report import label_colours, markdown, mean_ci, mean_ci_text
from .runs import evaluate_or_reuse, seed_groups
from .stats import ALPHA, compare, comparison_text

#: the overall figures of an evaluation that the noise figure reports: key -> (heading, digits)
NOISE_FIGURES = {"success_pct": ("success %", 1), "episode_length": ("episode length", 1), "spl": ("SPL", 3)}


def run_noise(scenes, runs: dict, out, *, ratios=(0.0, 0.25, 0.5, 1.0, 1.5, 2.0), samples: int = 50,
              episodes: int = 1000, max_steps: int | None = None, size: int = 64, workers: int = 1, seed: int = 0,
              models: dict | None = None, echo=print) -> dict:
    """Success rate against uniform position noise, as in the paper's Figure 4.

    At each ratio ρ every scene is rendered with ``samples`` views per state whose x, y
    offsets are uniform in ±ρ·α (view 0 stays nominal; the environment draws a random view
    each step), and each run in ``runs`` (label -> a run folder, or a list of run folders of
    one configuration, e.g. its seeds, trained on the scenes in the same order) is evaluated
    on the renders; a label's figures are the mean over its runs with the 95% confidence
    interval (Student's t; none for one run). Renders are cached under ``REPORT/renders/``,
    each evaluation in its run folder (:func:`~merlin.runs.evaluate_or_reuse`), on the runs' own fixed targets when
    they were trained toward some. Everything that can be checked is checked before the first
    render (:func:`seed_groups`, :func:`check_noise_runs`, the ratios, the report folder), and
    a refusal leaves no report folder. ``models``: label -> the model its runs must be.
    Writes ``noise.md``, ``noise.csv``, ``noise.json`` and ``noise.png``.
    """
    if not ratios or any(not (math.isfinite(r) and r >= 0) for r in ratios):
        raise GridnavError(f"--ratios {','.join(f'{r:g}' for r in ratios)}: the noise ratios must be finite numbers "
                           ">= 0, such as 0,0.5,1")
    groups = seed_groups(runs)
    targets = check_noise_runs(scenes, groups, models or {})
    for label, own in targets.items():
        echo(f"{label}: targets " + ("the runs' own fixed ones, " + "; ".join(
            f"{Path(scene).stem} {', '.join(map(str, t))}" if t else f"{Path(scene).stem} any"
            for scene, t in zip(scenes, own)) if own else "any state (trained on random targets)"))
    out = Path(out)
    check_output_folder(out)
    with output_folder(out):
        return _noise(scenes, groups, out, ratios, samples, episodes, max_steps, size, workers, seed, targets, echo)


def check_noise_runs(scenes, groups: dict, models: dict) -> dict:
    """Refuse, before anything renders, runs the noise figure cannot evaluate: a checkpoint that
    does not load, a run of another model than its label asks for (``models``: label -> model,
    e.g. MERLIN -> merlin), a run trained on another number of scenes, or on a scene other than
    the one given in its place (the training file's recorded scene SHA-256, else its name).
    Returns label -> the runs' fixed targets per scene (None: random targets)."""
    digests = [file_sha256(scene) for scene in scenes]
    targets = {}
    for label, folders in groups.items():
        for folder in folders:
            checkpoint = load_checkpoint(folder)  # a GridnavError naming the file when it is not a checkpoint
            config = saved_config(checkpoint["config"], str(Path(folder) / "checkpoint.pt"))
            wanted = models.get(label)
            if wanted and config.model != wanted:
                raise GridnavError(f"{folder}: a {config.model} run given as {label} (which takes {wanted} runs); "
                                   f"pass it under its own label, --run 'NAME={folder}'")
            if len(config.data) != len(scenes):
                raise GridnavError(f"{folder}: trained on {len(config.data)} environments but {len(scenes)} scenes "
                                   f"were given; pass the scenes of its training files, in order")
            for i, (scene, path) in enumerate(zip(scenes, locate_data(config.data, folder))):
                try:
                    with GridFile(path) as grid:
                        recorded, name = grid.provenance.get("scene_sha256"), grid.env_name
                except GridnavError:
                    continue  # the training file is not here: nothing to compare the scene with
                if (recorded and recorded != digests[i]) or (not recorded and name != Path(scene).stem):
                    raise GridnavError(f"{scene}: not the scene {folder} was trained on in place {i + 1} ({path}, "
                                       f"environment {name}); pass the scenes of its training files, in order")
            targets.setdefault(label, config.targets)
    return targets


def _noise(scenes, groups, out, ratios, samples, episodes, max_steps, size, workers, seed, targets, echo) -> dict:
    """:func:`run_noise` after its checks: render, evaluate, write."""
    renders = out / "renders"
    renders.mkdir(parents=True, exist_ok=True)
    rows = []
    for ratio in ratios:
        files = []
        for scene in scenes:
            path = renders / f"{Path(scene).stem}_uniform{ratio:g}_k{samples}.h5"
            rendered(RenderConfig(scene=str(scene), output=str(path), width=size, height=size, samples=samples,
                                  noise="uniform", noise_ratio=ratio, seed=seed, workers=workers),
                     progress=False, echo=echo)
            files.append(str(path))
        for label, folders in groups.items():
            reports = [evaluate_or_reuse(folder, files, episodes=episodes, seed=seed, max_steps=max_steps)
                       for folder in folders]
            row = {"ratio": ratio, "model": label, "runs": len(folders)}
            for key in NOISE_FIGURES:
                figure = mean_ci(report["overall"][key] for report in reports)
                row |= {key: figure["mean"], f"{key}_ci95": figure["ci95"]}
            row |= {"episodes": reports[0]["overall"]["episodes"], "max_steps": reports[0]["max_steps"],
                    "per_run": [{"run": str(folder), **{key: report["overall"][key] for key in NOISE_FIGURES}}
                                for folder, report in zip(folders, reports)]}
            rows.append(row)
            spread = "" if row["success_pct_ci95"] is None else f" ± {row['success_pct_ci95']:.1f}"
            echo(f"noise ratio {ratio:g}: {label} {row['success_pct']:.1f}{spread}% success "
                 f"({len(folders)} run{'s' if len(folders) > 1 else ''})")
    tests, tests_text = noise_tests(rows)
    paths = [out / f"noise.{suffix}" for suffix in ("md", "csv", "json")]
    with atomic_outputs(paths) as (md, csv_tmp, json_tmp):
        md.write_text(_noise_markdown(rows, episodes) + (tests_text and "\n" + tests_text))
        with open(csv_tmp, "w", newline="") as stream:
            writer = csv.DictWriter(stream, fieldnames=[key for key in rows[0] if key != "per_run"],
                                    extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)
        json_tmp.write_text(json.dumps({"scenes": [str(s) for s in scenes],
                                        "runs": {k: [str(f) for f in v] for k, v in groups.items()},
                                        "targets": targets,
                                        "samples": samples, "rows": rows, "tests": tests}, indent=2))
    _noise_plot(out / "noise.png", rows)
    return {"rows": rows}


def noise_tests(rows) -> tuple[list, str]:
    """At each ρ, every label against the first (MERLIN in the paper's figure) on success, the
    figure's primary metric (:func:`merlin.stats.compare`, unpaired: the labels' runs are not
    matched by seed here). The ρ levels reuse the same checkpoints, so the tests at several ρ
    are not independent of each other. ``rows``: a noise.json's ``rows``."""
    labels = list(dict.fromkeys(r["model"] for r in rows))
    out, lines = [], []
    for ratio in dict.fromkeys(r["ratio"] for r in rows):
        at = {r["model"]: [run["success_pct"] for run in r["per_run"]] for r in rows if r["ratio"] == ratio}
        for label in labels[1:]:
            if label not in at or labels[0] not in at:
                continue
            result = compare(at[labels[0]], at[label])
            if result["welch"] is None:  # a label of one run: nothing to test
                continue
            out.append({"ratio": ratio, "reference": labels[0], "model": label, "metric": "success_pct", **result})
            lines.append(f"| {ratio:g} | {labels[0]} − {label} | {comparison_text(result)} |")
    if not out:
        return out, ""
    head = (f"Tests of success %, each label against {labels[0]} at each ρ, two-sided at {ALPHA:g}: Welch's t "
            "(primary) and the exact permutation test over the runs; the levels share the same checkpoints, so "
            "they are not independent tests; a label of one run is not tested. \"Separated\" only where Welch's p "
            "is below the level.\n\n"
            "| ρ | comparison | result |\n| --- | --- | --- |\n")
    return out, head + "\n".join(lines) + "\n"


def _noise_markdown(rows, episodes: int) -> str:
    """The note and one table row per label and figure, one column per noise ratio: mean ± 95% CI."""
    ratios = list(dict.fromkeys(r["ratio"] for r in rows))
    columns = [f"ρ = {ratio:g}" for ratio in ratios]
    lines = []
    for label in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == label]
        for key, (heading, digits) in NOISE_FIGURES.items():
            cells = [mean_ci_text({"mean": r[key], "ci95": r[f"{key}_ci95"]}, digits) for r in mine]
            lines.append({"model (runs)": f"{label} ({mine[0]['runs']})", "figure": heading,
                          **dict(zip(columns, cells))})
    note = (f"Success against uniform position noise of ρ times the grid step; {episodes} episodes per run and "
            "noise level, sampled actions; mean ± 95% confidence interval over a label's runs (Student's t; "
            "one run has none).")
    return note + "\n\n" + markdown(["model (runs)", "figure", *columns], lines)


def _noise_plot(path: Path, rows):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    figure, axes = plt.subplots(figsize=(6, 4))
    labels = list(dict.fromkeys(r["model"] for r in rows))
    colours = label_colours(labels)
    for label in labels:
        mine = [r for r in rows if r["model"] == label]
        spread = [r["success_pct_ci95"] or 0.0 for r in mine]
        runs = mine[0]["runs"]
        axes.errorbar([100 * r["ratio"] for r in mine], [r["success_pct"] for r in mine],
                      yerr=spread if runs > 1 else None, marker="o", capsize=3, color=colours[label],
                      label=label if runs == 1 else f"{label} ({runs} runs, 95% CI)")
    axes.set_xlabel("uniform position noise (% of the grid step)")
    axes.set_ylabel("success %")
    axes.set_ylim(0, 102)
    axes.grid(alpha=0.3)
    axes.legend()
    figure.tight_layout()
    with atomic_output(path) as tmp:
        figure.savefig(tmp, format="png", dpi=120)
    plt.close(figure)
