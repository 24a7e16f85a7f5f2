"""``gridnav experiment ablation``: what MERLIN's lead over the Joint Expert is owed to.

Every row trains on all the grid files with the same options, budget, schedule and seeds
(the base configuration), and differs from it only in the model, as :data:`ROWS` lists:
MERLIN; without the room-classifier loss; with one expert; with one expert and no RC loss;
the Joint Expert (Zhu2017, one head); Zhu2017 with MERLIN's normalisation; Zhu2017 with
per-environment heads (an oracle told the room); Zhu2017 with MERLIN's room classifier; and
a Joint Expert as wide as it takes to have MERLIN's parameter count; MERLIN's gate supervised
by the room, or set to the room classifier's posterior; MERLIN without its LayerNorm; and
Zhu2017 + LayerNorm with its next-best-action predictor on the two branches (the level of
MERLIN's F(s)) instead of the fused layer. Each run is evaluated
on every environment with sampled and with greedy actions; the table gives mean ± 95%
confidence interval over the seeds (Student's t), the share of runs that converged and,
over those, the env steps and optimiser updates to convergence.

Written as ``ablation.md``, ``.csv``, ``.json`` and ``curves.png`` in the report folder;
finished runs are kept under ``runs/`` and reused, so a table can be completed over several
invocations (``--seeds 1``, then ``--seeds 3`` trains only the new seeds); each run's
evaluations are kept in its folder too (``evaluations/``) and reused while its checkpoint is
unchanged. ``--rows`` picks rows by key (:data:`ROW_KEYS`), e.g. the headline rows of a
setting too large for the whole table.
"""

import json
from dataclasses import fields, replace
from pathlib import Path

from gridnav.outputs import output_folder

from .config import TrainConfig
from .experiment import check_inputs
from .models import build_model, parameter_count
from .report import frozen_curve_area, markdown, mean_ci, mean_ci_text, write_curves, write_tables
from .runs import evaluate_or_reuse, train_or_reuse
from .stats import tests_table

#: (key, label, options that differ from the base configuration) of every row, in table order;
#: the key names the row on the command line (``--rows merlin,joint``).
ROWS = (
    ("merlin", "MERLIN", {"model": "merlin"}),
    ("no-rc", "MERLIN, no RC loss", {"model": "merlin", "room_weight": 0.0}),
    ("one-expert", "MERLIN, one expert", {"model": "merlin", "experts": 1}),
    ("one-expert-no-rc", "MERLIN, one expert, no RC loss", {"model": "merlin", "experts": 1, "room_weight": 0.0}),
    ("joint", "Joint Expert", {"model": "zhu2017"}),
    ("zhu-norm", "Zhu2017 + MERLIN's LayerNorm", {"model": "zhu2017", "zhu_norm": True}),
    ("oracle", "Zhu2017, per-env heads (oracle)", {"model": "zhu2017", "zhu_heads": "per-env"}),
    ("zhu-rc", "Zhu2017 + RC", {"model": "zhu2017", "zhu_room_classifier": True}),
    ("joint-wide", "Joint Expert, MERLIN's size", {"model": "zhu2017", "zhu_width": "match"}),
    ("gate-supervised", "MERLIN, gate supervised by the room", {"model": "merlin", "gate": "supervised"}),
    ("gate-rc", "MERLIN, gate = RC's posterior", {"model": "merlin", "gate": "rc"}),
    ("no-norm", "MERLIN, no LayerNorm", {"model": "merlin", "merlin_norm": False}),
    ("zhu-norm-aux-siamese", "Zhu2017 + LayerNorm, predictor on the branches",
     {"model": "zhu2017", "zhu_norm": True, "zhu_aux_input": "siamese"}),
)
ROW_KEYS = tuple(key for key, _, _ in ROWS)
#: The model options a row sets; every other option is the base configuration's.
MODEL_OPTIONS = ("model", "experts", "zhu_heads", "zhu_width", "zhu_norm", "zhu_room_classifier", "gate",
                 "merlin_norm", "zhu_aux_input")

def row_configs(base: TrainConfig, n_envs: int, keys=None) -> list[tuple[str, TrainConfig]]:
    """(label, configuration) of every row (of the rows ``keys`` name, in table order): the
    base with the row's model options."""
    defaults = {f.name: f.default for f in fields(TrainConfig) if f.name in MODEL_OPTIONS}
    rows = []
    for key, label, changes in ROWS:
        if keys is not None and key not in keys:
            continue
        changes = dict(changes)
        if changes.get("zhu_width") == "match":
            target = parameter_count(build_model(replace(base, **(defaults | {"model": "merlin"})), n_envs))
            changes["zhu_width"] = matching_width(base, n_envs, target)
        rows.append((label, replace(base, **(defaults | changes))))
    return rows


def matching_width(base: TrainConfig, n_envs: int, parameters: int) -> int:
    """The zhu2017 width whose parameter count is closest to ``parameters``."""
    def count(width):
        return parameter_count(build_model(replace(base, model="zhu2017", zhu_heads="shared", zhu_norm=False,
                                                   zhu_room_classifier=False, zhu_width=width), n_envs))

    low, high = 1, 8192
    while high - low > 1:  # the count grows with the width
        middle = (low + high) // 2
        low, high = (middle, high) if count(middle) <= parameters else (low, middle)
    return min((low, high), key=lambda w: abs(count(w) - parameters))


def run_ablation(files, out, base: TrainConfig, *, seeds: int = 3, episodes: int = 1000, runs=None,
                 device="cpu", rows=None, echo=print) -> dict:
    """Train, evaluate (sampled and greedy) and tabulate every row, or the rows whose keys
    ``rows`` lists (see the module docstring); the run folders go under ``runs`` (default
    OUT/runs), which another report may share."""
    out = Path(out)
    runs = Path(runs) if runs is not None else out / "runs"
    check_inputs(files, out, runs)
    with output_folder(out), output_folder(runs):  # made now; removed again if a refusal leaves them empty
        files = [str(f) for f in files]
        base = replace(base, data=files)
        results = []
        for label, config in row_configs(base, len(files), rows):
            for seed in range(base.seed, base.seed + seeds):
                run = runs / f"{_slug(label)}_seed{seed}"
                seeded = replace(config, seed=seed)
                summary = train_or_reuse(run, seeded, label, echo, device)
                sampled = evaluate_or_reuse(run, files, episodes=episodes, seed=seed, targets=base.targets,
                                            device=device)
                greedy = evaluate_or_reuse(run, files, episodes=episodes, seed=seed, targets=base.targets,
                                           greedy=True, device=device)
                results.append({"label": label, "seed": seed, "run": str(run), "summary": summary,
                                "parameters": parameter_count(build_model(seeded, len(files))),
                                "sampled": sampled, "greedy": greedy})
        table = _tabulate(results, base, episodes)
        _write(out, table, results)
        write_curves(out / "curves.png", [dict(r, evaluation=r["sampled"]) for r in results])
        echo((out / "ablation.md").read_text())
        return table


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label.lower()).strip("_").replace("__", "_")


def _tabulate(results, base: TrainConfig, episodes: int) -> dict:
    rows = []
    for label in dict.fromkeys(r["label"] for r in results):
        mine = [r for r in results if r["label"] == label]
        converged = [r["summary"]["converged"] for r in mine if r["summary"]["converged"]]
        rows.append({
            "model": label, "seeds": len(mine), "parameters": mine[0]["parameters"],
            "success_pct": mean_ci(r["sampled"]["overall"]["success_pct"] for r in mine),
            "greedy_success_pct": mean_ci(r["greedy"]["overall"]["success_pct"] for r in mine),
            "spl": mean_ci(r["sampled"]["overall"]["spl"] for r in mine),
            "greedy_spl": mean_ci(r["greedy"]["overall"]["spl"] for r in mine),
            "episode_length": mean_ci(r["sampled"]["overall"]["episode_length"] for r in mine),
            "rc_accuracy_pct": mean_ci(r["sampled"]["overall"]["rc_accuracy_pct"] for r in mine),
            "converged_runs": len(converged),
            "converge_step": mean_ci(c["step"] for c in converged),
            "converge_updates": mean_ci(c.get("updates") for c in converged),
            # every run, one that did not converge counted at its last step: a lower bound of the mean
            "converge_step_all": mean_ci((r["summary"]["converged"] or {}).get("step", r["summary"]["steps"])
                                         for r in mine),
            "steps": mean_ci(r["summary"]["steps"] for r in mine),
            "updates": mean_ci(r["summary"]["updates"] for r in mine),
            "seconds": mean_ci(r["summary"].get("training_seconds") or r["summary"]["seconds"] for r in mine),
        })
    task = "random targets" if base.targets is None else "fixed targets"
    return {"files": list(base.data), "task": task, "episodes": episodes, "base": base.to_dict(), "rows": rows}


HEADER = ["model", "parameters", "reach goal % (sampled)", "reach goal % (greedy)", "SPL (sampled)", "SPL (greedy)",
          "ep. length (sampled)", "RC accuracy %", "converged runs", "converge step", "converge updates",
          "updates per run", "minutes per run"]


def _write(out: Path, table: dict, results):
    rows, text = [], mean_ci_text
    for row in table["rows"]:
        minutes = row["seconds"] and {**row["seconds"], "mean": row["seconds"]["mean"] / 60,
                                      "ci95": row["seconds"]["ci95"] and row["seconds"]["ci95"] / 60}
        cells = [row["model"], f"{row['parameters'] / 1e6:.2f}M", text(row["success_pct"]),
                 text(row["greedy_success_pct"]), text(row["spl"], 3), text(row["greedy_spl"], 3),
                 text(row["episode_length"]), text(row["rc_accuracy_pct"]), f"{row['converged_runs']}/{row['seeds']}",
                 _converge_text(row), text(row["converge_updates"], 0), text(row["updates"], 0),
                 text(minutes)]
        rows.append(dict(zip(HEADER, cells)))
    base = table["base"]
    seeds = sorted({r["seed"] for r in results})
    note = (f"{table['task'].capitalize()}, {len(table['files'])} environments; every row trained for {base['steps']} "
            f"env steps with the same options and seeds {', '.join(map(str, seeds))} (lr {base['lr']:g}, "
            f"{base['lr_schedule']} schedule); mean ± 95% confidence interval over the seeds (Student's t). "
            f"Evaluated on {table['episodes']} episodes per run, sampled and greedy actions. Converge step and "
            f"updates: the first step at which every environment's rolling success over {base['window']} episodes "
            f"reached {base['converged_at']:.0%}, over the runs that converged; where some did not, the converge "
            f"step is '≥' the mean over every run with those counted at their last step (a lower bound), the "
            f"converged runs' own mean in brackets.")
    runs = [{k: r[k] for k in ("label", "seed", "run", "parameters", "summary", "sampled", "greedy")} for r in results]
    tests, tests_text = ablation_tests(results)
    end, end_text = end_of_training(results)
    write_tables(out / "ablation", note, HEADER, rows, table | {"runs": runs, "tests": tests, "end_of_training": end},
                 more=_runs_table(results) + "\n" + end_text + (tests_text and "\n" + tests_text))


def _converge_text(row) -> str:
    if row["converged_runs"] == row["seeds"] or not row.get("converge_step_all"):
        return mean_ci_text(row["converge_step"], 0)
    own = f" ({mean_ci_text(row['converge_step'], 0)})" if row["converge_step"] else ""
    return f"≥ {row['converge_step_all']['mean']:,.0f}{own}"


#: The options that decide how a run's training ends (its budget, learner, schedule and
#: finishing phase): a fair comparison has one value of each for every run.
END_OPTIONS = ("steps", "algo", "workers", "envs_per_worker", "t_max", "optimizer", "lr", "lr_schedule",
               "loss_reduction", "grad_clip", "rmsprop_eps", "finish_steps", "finish_lr_factor", "stop_at_convergence")


def end_of_training(results) -> tuple[dict, str]:
    """How each run's training ended, read from its own ``config.json`` and ``summary.json``
    (not from the command's options: a reused run may be older): per option of
    :data:`END_OPTIONS`, its value in every run or the runs of each value; the env steps and
    updates trained; which runs had a finishing phase and which stopped before their budget.
    (dict for the JSON, markdown)."""
    from .config import saved_config

    runs = []
    for r in results:
        folder = Path(r["run"])
        config = saved_config(json.loads((folder / "config.json").read_text()), str(folder / "config.json"))
        summary = r["summary"]
        runs.append({"run": folder.name, "options": {k: getattr(config, k) for k in END_OPTIONS},
                     "steps": summary["steps"], "updates": summary["updates"],
                     "finishing_phase": bool(summary.get("finish")),
                     "stopped_early": summary["steps"] < config.steps})
    options = {}
    for key in END_OPTIONS:
        values = {}
        for run in runs:
            values.setdefault(json.dumps(run["options"][key]), []).append(run["run"])
        options[key] = {"same": len(values) == 1, "values": {v: names for v, names in values.items()}}
    same = [k for k in END_OPTIONS if options[k]["same"]]
    differ = [k for k in END_OPTIONS if not options[k]["same"]]
    finished = [r["run"] for r in runs if r["finishing_phase"]]
    early = [r["run"] for r in runs if r["stopped_early"]]
    steps, updates = [r["steps"] for r in runs], [r["updates"] for r in runs]
    lines = [f"End of training, from each run's own config.json and summary.json ({len(runs)} runs):", "",
             "- the same in every run: " + ", ".join(f"{k} {json.loads(next(iter(options[k]['values'])))}"
                                                     for k in same)]
    for key in differ:
        lines.append(f"- **{key} differs**: " + "; ".join(f"{json.loads(v)} in {', '.join(names)}"
                                                         for v, names in options[key]["values"].items()))
    lines += [f"- env steps trained {min(steps):,}–{max(steps):,}, updates {min(updates):,}–{max(updates):,}",
              "- a finishing phase: " + (", ".join(finished) if finished else "none"),
              "- stopped before the budget: " + (", ".join(early) if early else "none"), ""]
    # stop_at_convergence may differ where no run stopped early: it did not act
    acted = [k for k in differ if k != "stop_at_convergence" or early]
    if 0 < len(finished) < len(runs):
        acted.append("the finishing phase")
    same_end = not acted
    if not same_end:
        verdict = f"**Not the same end for every run** ({', '.join(acted)}): compare the rows with care."
    elif early:
        verdict = (f"The same rule for every run: the {len(early)} listed stopped at convergence, the others at the "
                   "budget" + (", each after a finishing phase." if finished else "."))
    else:
        verdict = "The same end for every run" + (", each with a finishing phase." if finished else ".")
    lines.append(verdict)
    return {"runs": runs, "options": options, "same_end": same_end}, "\n".join(lines) + "\n"


#: The primary metrics the tests compare, fixed before the runs: (key, name, digits).
PRIMARY = (("success_pct", "reach goal % (sampled)", 1), ("spl", "SPL (sampled)", 3),
           ("greedy_success_pct", "reach goal % (greedy)", 1), ("curve_auc_pct", "frozen-curve AUC %", 1))


def ablation_tests(results, reference: str | None = None) -> tuple[list, str]:
    """Every row against ``reference`` (default: the first, MERLIN where it is in the table) on
    :data:`PRIMARY` (:func:`merlin.stats.tests_table`); ``results``: the ablation's runs (an
    ablation.json's ``runs``)."""
    groups = {}
    for r in results:
        groups.setdefault(r["label"], []).append({
            "seed": r["seed"], "success_pct": r["sampled"]["overall"]["success_pct"],
            "spl": r["sampled"]["overall"]["spl"], "greedy_success_pct": r["greedy"]["overall"]["success_pct"],
            "curve_auc_pct": frozen_curve_area(r["run"])})
    return tests_table(groups, reference or next(iter(groups), None), PRIMARY) if groups else ([], "")


def _runs_table(results) -> str:
    """Every run on its own: the final evaluation per environment, and when it met the criterion."""
    names = [e["env"] for e in results[0]["sampled"]["environments"]] if results else []
    header = (["model", "seed", "reach goal % (sampled)", "reach goal % (greedy)", "SPL (sampled)"]
              + [f"{n} % (sampled)" for n in names] + ["met the criterion at", "updates then", "minutes then",
                                                       "minutes in all"])
    rows = []
    for r in results:
        sampled, greedy, summary = r["sampled"], r["greedy"], r["summary"]
        converged = summary.get("converged") or {}
        total = summary.get("training_seconds") or summary["seconds"]
        cells = [r["label"], str(r["seed"]), f"{sampled['overall']['success_pct']:.1f}",
                 f"{greedy['overall']['success_pct']:.1f}", f"{sampled['overall']['spl']:.3f}",
                 *(f"{e['success_pct']:.1f}" for e in sampled["environments"]),
                 f"{converged['step']:,}" if converged else "–",
                 f"{converged['updates']:,}" if converged.get("updates") is not None else "–",
                 f"{converged['seconds'] / 60:.0f}" if converged.get("seconds") is not None else "–",
                 f"{total / 60:.0f}"]
        rows.append(dict(zip(header, cells)))
    return f"Each run ({len(rows)}):\n\n" + markdown(header, rows)
