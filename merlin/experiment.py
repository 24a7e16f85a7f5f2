"""``gridnav experiment table``: the paper's Tables 1 and 2 on any set of grid files.

Models, each trained with the same budget (``steps`` env steps) and the same seeds:
Expert_i (zhu2017 on environment i alone), the Joint Expert (zhu2017 on all environments)
and MERLIN (on all). Each is evaluated on every environment, and so is a uniform random
policy ("Random walk", the reference a learnt policy must beat). The table gives, per model,
the average episode length on each environment and overall, the average reach-goal %
over the environments, SPL, collisions per episode, the room classifier's accuracy (MERLIN)
and the convergence step and updates; with several seeds, mean ± 95% confidence interval
over the seeds (Student's t). Written as ``table.md``, ``table.csv`` and ``table.json``
(which also holds every run's summary and full per-environment evaluation), with the
learning curves (rolling success, averaged over the environments a model trains on, against
env steps) in ``curves.png``. Finished runs are kept under ``runs/`` and reused when the
table is made again with the same options; stopped ones are resumed.

With fixed ``targets`` (per environment), every model is evaluated on those targets, and an
Expert_i trains on its own environment's targets, as in Zhu et al.'s per-scene targets.
"""

from dataclasses import replace
from pathlib import Path

from gridnav.data.dataset import GridFile
from gridnav.outputs import check_output_folder, output_folder

from .config import TrainConfig
from .evaluate import random_walk
from .noise import NOISE_FIGURES, check_noise_runs, run_noise  # noqa: F401  (public here too: its former home)
from .report import frozen_curve, frozen_curve_area, mean_ci, write_curves, write_tables  # noqa: F401
from .runs import (  # noqa: F401  (public here too: the run cache's former home)
    IDENTITY_FREE,
    SEED_FREE,
    drop_superseded,
    evaluate_or_reuse,
    evaluated,
    run_state,
    seed_groups,
    train_or_reuse,
    trained,
)
from .stats import tests_table

RANDOM = "Random walk"


def models_for(n_files: int) -> list[tuple[str, str, list[int]]]:
    """(label, model, indices of its training files) of every model in the table."""
    rows = [(f"Expert_{i + 1}", "zhu2017", [i]) for i in range(n_files)]
    rows.append(("Joint Expert", "zhu2017", list(range(n_files))))
    rows.append(("MERLIN", "merlin", list(range(n_files))))
    return rows


def run_table(files, out, base: TrainConfig, *, seeds: int = 1, episodes: int = 1000, runs=None, device="cpu",
              echo=print) -> dict:
    """Train, evaluate and tabulate every model (see the module docstring); the run folders
    go under ``runs`` (default OUT/runs), which another report may share."""
    out = Path(out)
    runs = Path(runs) if runs is not None else out / "runs"
    check_inputs(files, out, runs)
    with output_folder(out), output_folder(runs):  # made now; removed again if a refusal leaves them empty
        files = [str(f) for f in files]
        results = []
        for label, model, own in models_for(len(files)):
            data = [files[i] for i in own]
            targets = None if base.targets is None else [base.targets[i] for i in own]  # an Expert_i: its own
            for seed in range(base.seed, base.seed + seeds):
                run = runs / f"{label.replace(' ', '_').lower()}_seed{seed}"
                config = replace(base, model=model, data=data, seed=seed, zhu_heads="shared", targets=targets)
                summary = train_or_reuse(run, config, label, echo, device)
                report = evaluate_or_reuse(run, files, episodes=episodes, seed=seed, targets=base.targets,
                                           device=device)
                results.append({"label": label, "seed": seed, "run": str(run), "summary": summary,
                                "evaluation": report})
        for seed in range(base.seed, base.seed + seeds):  # the reference: the same starts and targets, uniform actions
            report = random_walk(files, episodes=episodes, seed=seed, max_steps=base.max_steps, targets=base.targets)
            results.append({"label": RANDOM, "seed": seed, "run": None, "summary": None, "evaluation": report})
        table = _tabulate(files, results)
        _write(out, table, results)
        write_curves(out / "curves.png", results)
        echo((out / "table.md").read_text())
        return table


def check_inputs(files, out, runs=None):
    """Before anything is trained, rendered or made: every grid file opens as a grid file (a
    file that is not HDF5, truncated, of another schema, or a URL nobody serves is refused by
    name), and the report and run folders can be made where they are asked for."""
    for path in files:
        with GridFile(path):
            pass
    for folder in (out, runs):
        if folder is not None:
            check_output_folder(folder)


def _tabulate(files, results) -> dict:
    names = [r["evaluation"]["environments"][i]["env"] for r in results[:1] for i in range(len(files))]
    rows = []
    for label in dict.fromkeys(r["label"] for r in results):
        mine = [r for r in results if r["label"] == label]

        envs = [mean_ci([r["evaluation"]["environments"][i]["episode_length"] for r in mine])
                for i in range(len(files))]
        reached = [mean_ci([r["evaluation"]["environments"][i]["success_pct"] for r in mine])
                   for i in range(len(files))]
        converged = [r["summary"]["converged"] if r["summary"] and r["summary"]["converged"] else None
                     for r in mine]
        rows.append({
            "model": label,
            "episode_length": dict(zip(names, envs)),
            "env_success_pct": dict(zip(names, reached)),
            "overall_episode_length": mean_ci([r["evaluation"]["overall"]["episode_length"] for r in mine]),
            "success_pct": mean_ci([r["evaluation"]["overall"]["success_pct"] for r in mine]),
            "spl": mean_ci([r["evaluation"]["overall"]["spl"] for r in mine]),
            "collisions": mean_ci([r["evaluation"]["overall"]["collisions"] for r in mine]),
            "rc_accuracy_pct": mean_ci([r["evaluation"]["overall"]["rc_accuracy_pct"] for r in mine]),
            "converge_step": mean_ci([c and c["step"] for c in converged]),
            "converge_updates": mean_ci([c and c.get("updates") for c in converged]),
            "converged_runs": sum(c is not None for c in converged),
            "seeds": len(mine),
        })
    return {"environments": names, "files": list(files), "rows": rows}


def _text(value, digits=2) -> str:
    """mean ± the half-width of its 95% confidence interval (the mean alone for one seed)."""
    if value is None:
        return "–"
    if value["ci95"] is not None:
        return f"{value['mean']:.{digits}f} ± {value['ci95']:.{digits}f}"
    return f"{value['mean']:.{digits}f}"


def _write(out: Path, table: dict, results):
    names = table["environments"]
    header = ["model"] + [f"{n} ep. length" for n in names] + [f"{n} reach goal %" for n in names] + [
        "avg. ep. length", "reach goal %", "SPL",
                                                               "collisions / episode", "RC accuracy %",
                                                               "converge step", "converge updates"]
    csv_rows = []
    for row in table["rows"]:
        converge = row["converge_step"]
        converge_text = _text(converge, 0) + ("" if row["converged_runs"] == row["seeds"] else
                                              f" ({row['converged_runs']}/{row['seeds']} runs)")
        if converge is None:
            converge_text = "–" if row["model"] == RANDOM else "not converged"
        cells = ([row["model"]] + [_text(row["episode_length"][n]) for n in names]
                 + [_text(row["env_success_pct"][n], 1) for n in names]
                 + [_text(row["overall_episode_length"]), _text(row["success_pct"], 1), _text(row["spl"], 3),
                    _text(row["collisions"]), _text(row["rc_accuracy_pct"], 1), converge_text,
                    _text(row["converge_updates"], 0)])
        csv_rows.append(dict(zip(header, cells)))
    steps = results[0]["summary"]["steps"] if results else 0
    seeds = table["rows"][0]["seeds"] if table["rows"] else 0
    note = (f"Each model trained for {steps} env steps per run, {seeds} seed(s), mean ± 95% confidence interval "
            f"over the seeds (Student's t); evaluated on every environment "
            f"({results[0]['evaluation']['overall']['episodes'] if results else 0} episodes per model and seed, "
            f"sampled actions). Converge step: the first step at which every training environment's rolling "
            f"success over 100 episodes reached 99%. {RANDOM}: uniform random actions on the same starts and "
            f"targets, untrained, for reference.")
    runs = [{"label": r["label"], "seed": r["seed"], "run": r["run"], "summary": r["summary"],
             "evaluation": r["evaluation"]} for r in results]  # per environment: success, SPL, collisions
    tests, tests_text = table_tests(results)
    write_tables(out / "table", note, header, csv_rows, table | {"runs": runs, "tests": tests}, more=tests_text)


def table_tests(results) -> tuple[list, str]:
    """Every model against MERLIN on :data:`PRIMARY` (:func:`merlin.stats.tests_table`);
    ``results``: the table's runs (a table.json's ``runs``; tables before this change named
    the label ``model``)."""
    groups = {}
    for r in results:
        label = r.get("label", r.get("model"))
        if label != RANDOM:
            groups.setdefault(label, []).append({
                "seed": r["seed"], "success_pct": r["evaluation"]["overall"]["success_pct"],
                "spl": r["evaluation"]["overall"]["spl"], "curve_auc_pct": frozen_curve_area(r["run"])})
    return tests_table(groups, "MERLIN", PRIMARY) if "MERLIN" in groups else ([], "")


#: The primary metrics the tests compare, fixed before the runs: (key, name, digits).
PRIMARY = (("success_pct", "reach goal %", 1), ("spl", "SPL", 3), ("curve_auc_pct", "frozen-curve AUC %", 1))


