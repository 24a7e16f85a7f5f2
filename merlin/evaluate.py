"""``gridnav evaluate``: a trained run on grid files, measured the way the paper reports it.

Per environment and overall (the mean over environments): average episode length (every
episode, capped at t_lm), success %, collisions per episode, SPL (the mean over episodes of
success · shortest / max(length, shortest)), and for MERLIN the room classifier's accuracy
over every step and its attention (per expert, the mean weight over every step and the
share of steps it weighs most: whether the experts divide the rooms); and success % and SPL
by the start–target distance (the shortest path in actions, in the bins of
``DISTANCE_BINS``), per environment and pooled over them. Episodes are split equally
across the environments; the i-th file is
taken to be the i-th training environment (its room label, and its fixed targets when the
run was trained with ``targets``), so files other than the training files, such as a
noisier rendering of the same scenes, are evaluated in order. A zhu2017 model with one
shared head uses no environment label and can be evaluated on any number of files (an
Expert_i on every environment, as in the paper's tables).
"""

import functools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from gridnav.data.remote import is_url
from gridnav.env import GridNavEnv, Rewards, resolve_device
from gridnav.errors import GridnavError
from gridnav.outputs import atomic_outputs

from .checkpoint import load_checkpoint, restore_model
from .config import saved_config
from .models import build_model, images
from .report import markdown

#: The version of a report's contents: kept reports of another version are made again
#: (2: ``by_distance`` added; 3: ``attention``).
REPORT_FORMAT = 3

#: Bins of the start–target shortest path (actions) for the success-by-distance breakdown:
#: (lowest, highest), ``None`` for no upper end. Fixed, so that runs and models compare.
DISTANCE_BINS = ((1, 5), (6, 10), (11, 15), (16, 20), (21, None))


def load_run(run):
    """(config, model in eval mode, step) of the checkpoint in a run folder."""
    checkpoint = load_checkpoint(run)
    config = saved_config(checkpoint["config"], str(Path(run) / "checkpoint.pt"))
    config = replace(config, data=locate_data(config.data, run))
    model = build_model(config, len(config.data))
    restore_model(Path(run) / "checkpoint.pt", model, checkpoint["model"])
    model.eval()
    return config, model, int(checkpoint["step"])


def locate_data(paths, run) -> list[str]:
    """A run's training files as this process can open them. A run stores ``--data`` as given,
    often relative to where it was trained; a relative path missing from here is looked for
    from the run folder and each folder above it (a run under ``results/.../runs/`` finds the
    repository's ``data/``), and kept as stored when found nowhere (the error names it)."""
    found = []
    for path in paths:
        if is_url(path):
            found.append(path)
            continue
        path = Path(path)
        if not path.is_absolute() and not path.exists():
            for folder in [Path(run).resolve(), *Path(run).resolve().parents]:
                if (folder / path).exists():
                    path = folder / path
                    break
        found.append(str(path))
    return found


class UniformPolicy:
    """The random-walk reference: every action with probability 1/4, whatever the views."""

    def encode_target(self, target):
        return torch.zeros(len(target), 1)

    def __call__(self, current, env_index=None, target_code=None):
        return {"policy": torch.full((len(current), 4), 0.25), "value": torch.zeros(len(current))}


def evaluate(run, data=None, *, episodes: int = 1000, greedy: bool = False, seed: int = 0,
             max_steps: int | None = None, targets=None, batch: int = 64, device="cpu") -> dict:
    """Evaluate the checkpoint in ``run`` on ``data`` (default: its training files).

    ``targets``: per file, the target states to draw from (default: the run's own fixed
    targets when ``data`` has as many files as it was trained on, else every state).
    Up to ``batch`` episodes of one environment are stepped together, one forward pass for
    all of them; the result depends on ``seed`` and ``batch``, not on the machine's speed.
    """

    config, model, step = load_run(run)
    device = resolve_device(device)
    model.to(device)
    data = list(data or config.data)
    labelled = config.model == "merlin" or config.zhu_heads == "per-env" or config.zhu_room_classifier  # rooms matter
    if labelled and len(data) != len(config.data):
        raise GridnavError(f"{run} was trained on {len(config.data)} environments but {len(data)} files were given; "
                           f"pass one file per training environment, in the training order")
    if targets is None and len(data) == len(config.data):
        targets = config.targets
    report = evaluate_policy(model, data, image_size=config.image_size, max_steps=max_steps or config.max_steps,
                             rewards=config.rewards(shaped=False), targets=targets,
                             episodes=episodes, greedy=greedy, seed=seed, batch=batch, device=device)
    return {"run": str(run), "model": config.model, "steps": step, "device": str(device), **report}


def random_walk(data, *, episodes: int = 1000, seed: int = 0, max_steps: int = 200, targets=None,
                batch: int = 64) -> dict:
    """The same measures for a uniform random policy: the reference a learnt policy must beat.
    With the same ``seed``, ``episodes`` and ``targets`` it meets the same starts and targets."""
    report = evaluate_policy(UniformPolicy(), list(data), image_size=8, max_steps=max_steps,  # views unseen
                             targets=targets, episodes=episodes, seed=seed, batch=batch)
    return {"run": None, "model": "random", "steps": 0, **report}


def _keeps_threads(function):
    """``function`` runs as it sets torch's threads, and the caller's thread count is restored
    after it (an evaluation on one thread had left a training process there: issue 26)."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        threads = torch.get_num_threads()
        try:
            return function(*args, **kwargs)
        finally:
            torch.set_num_threads(threads)

    return wrapper


@_keeps_threads
def evaluate_policy(model, data, *, image_size: int, max_steps: int, rewards=None, targets=None,
                    episodes: int = 1000, greedy: bool = False, seed: int = 0, batch: int = 64,
                    environments=None, device="cpu", per_episode: bool = False) -> dict:
    """Episodes of ``model`` (anything with MERLIN's ``encode_target`` and call interface)
    on the grid files ``data``, split equally over them; the per-environment and overall
    measures (see :func:`evaluate`). ``environments``: the files already loaded (with their
    targets), as :func:`gridnav.env.load_environments` gives them. ``device``: where the model
    is (its inputs go there). ``per_episode``: each environment's result also lists its
    episodes (``each_episode``) as ``[start, target, last state, success, steps, shortest
    path]`` (states by index; the last state is where a failed episode was truncated). It
    runs on one torch thread and gives the caller back its own thread count."""
    device = torch.device(device)

    if targets is not None and len(targets) != len(data):
        raise GridnavError(f"targets lists {len(targets)} environments but {len(data)} files were given")
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    if environments is not None:
        first = GridNavEnv(environments=environments, max_steps=max_steps, rewards=rewards or Rewards())
    else:
        first = GridNavEnv(data, image_size=image_size, max_steps=max_steps, rewards=rewards or Rewards(),
                           targets=targets)
    slots = [first] + [GridNavEnv(environments=first.environments, max_steps=first.max_steps, rewards=first.rewards)
                       for _ in range(max(1, batch) - 1)]
    n_envs = len(data)
    if episodes < n_envs:
        raise GridnavError(f"{episodes} episodes cannot cover {n_envs} environments; pass --episodes {n_envs} or more")
    per_env = [episodes // n_envs + (1 if e < episodes % n_envs else 0) for e in range(n_envs)]
    rng = np.random.default_rng(seed)
    results, pooled = [], []
    with torch.no_grad():
        for e, count in enumerate(per_env):
            episode_seeds = [int(x) for x in rng.integers(2**31, size=count)][::-1]
            run = _episodes(model, slots, e, episode_seeds, greedy, device)
            lengths, successes, collisions, spl, distances = (np.array(c, dtype=float)
                                                              for c in list(zip(*run["outcomes"]))[:5])
            pooled.append((successes, spl, distances))
            weight_sum, first_choice = run["weight_sum"], run["first_choice"]
            results.append({
                "env": first.environments[e].name, "file": str(data[e]), "episodes": count,
                "episode_length": float(lengths.mean()), "success_pct": 100 * float(successes.mean()),
                "collisions": float(collisions.mean()), "spl": float(spl.mean()),
                "rc_accuracy_pct": 100 * run["rc_right"] / run["rc_steps"] if run["rc_steps"] else None,
                "by_distance": by_distance(successes, spl, distances),
                "attention": None if not torch.is_tensor(weight_sum) else {
                    "mean_weight": (weight_sum / int(first_choice.sum())).tolist(),
                    "first_choice_pct": (100 * first_choice / first_choice.sum()).tolist()},
            })
            if per_episode:
                results[-1]["each_episode"] = [[start, target, last, int(success), steps, shortest]
                                           for steps, success, _, _, shortest, start, target, last in run["outcomes"]]
    overall = {key: float(np.mean([r[key] for r in results])) for key in
               ("episode_length", "success_pct", "collisions", "spl")}
    rc = [r["rc_accuracy_pct"] for r in results if r["rc_accuracy_pct"] is not None]
    overall.update(env="overall", file="", episodes=int(sum(per_env)),
                   rc_accuracy_pct=float(np.mean(rc)) if rc else None,
                   by_distance=by_distance(*(np.concatenate(c) for c in zip(*pooled))))
    return {"greedy": greedy, "seed": seed, "max_steps": max_steps, "batch": len(slots), "environments": results,
            "overall": overall}


def _episodes(model, slots, e: int, episode_seeds: list, greedy: bool, device) -> dict:
    """The episodes of environment ``e``, one per seed of ``episode_seeds`` (taken from its
    end), stepped over the ``slots`` at once (one batched forward a step): their outcomes
    (length, success, collisions, SPL, shortest path, start, target, last state), the room
    classifier's right answers and steps, and MERLIN's attention (summed weights, argmax
    counts per expert; 0 without)."""
    outcomes, rc_right, rc_steps = [], 0, 0
    weight_sum, first_choice = 0, 0
    observations, codes, starts = {}, {}, {}  # per busy slot: its observation, its target's code, its start

    def begin(j):
        obs, info = slots[j].reset(seed=episode_seeds.pop(), options={"env_index": e})
        observations[j], starts[j] = obs, info["state"]
        codes[j] = model.encode_target(images(obs["target"][None]).to(device))[0]

    for j in range(min(len(slots), len(episode_seeds))):
        begin(j)
    while observations:
        active = sorted(observations)
        out = model(images(np.stack([observations[j]["current"] for j in active])).to(device),
                    env_index=torch.full((len(active),), e, device=device),
                    target_code=torch.stack([codes[j] for j in active]))
        if "room_logits" in out:
            rc_right += int((out["room_logits"].argmax(1) == e).sum())
            rc_steps += len(active)
        if "weights" in out:
            weights = out["weights"].cpu()
            weight_sum = weight_sum + weights.sum(0)
            first_choice = first_choice + torch.bincount(weights.argmax(1), minlength=weights.shape[1])
        policy = out["policy"]
        actions = policy.argmax(1) if greedy else torch.multinomial(policy, 1).squeeze(1)
        for j, action in zip(active, actions.tolist()):
            obs, _, terminated, truncated, info = slots[j].step(action)
            observations[j] = obs
            if terminated or truncated:
                shortest = info["shortest_path"]
                outcomes.append((info["steps"], terminated, info["collisions"],
                                 terminated * shortest / max(info["steps"], shortest), shortest,
                                 starts[j], info["target"], info["state"]))
                del observations[j]
                if episode_seeds:
                    begin(j)
    return {"outcomes": outcomes, "rc_right": rc_right, "rc_steps": rc_steps, "weight_sum": weight_sum,
            "first_choice": first_choice}


def by_distance(successes, spl, distances) -> list[dict]:
    """Success % and SPL of the episodes in each of ``DISTANCE_BINS`` (start–target shortest
    path); ``None`` for a bin without episodes."""
    rows = []
    for low, high in DISTANCE_BINS:
        inside = (distances >= low) & (distances <= (np.inf if high is None else high))
        n = int(inside.sum())
        rows.append({"distance": f"{low}–{high}" if high else f"{low}+", "low": low, "high": high, "episodes": n,
                     "success_pct": 100 * float(successes[inside].mean()) if n else None,
                     "spl": float(spl[inside].mean()) if n else None})
    return rows


def distance_table(report: dict) -> str:
    """Success % (episodes) by start–target distance, one column per environment and pooled."""
    columns = report["environments"] + [report["overall"]]
    header = ["shortest path (actions)"] + [c["env"] for c in columns]
    rows = []
    for k in range(len(DISTANCE_BINS)):
        bins = [c["by_distance"][k] for c in columns]
        cells = ["–" if b["episodes"] == 0 else f"{b['success_pct']:.1f} ({b['episodes']})" for b in bins]
        rows.append(dict(zip(header, [bins[0]["distance"], *cells])))
    return "Success % (episodes) by start–target distance\n\n" + markdown(header, rows)


def markdown_table(report: dict) -> str:
    """The evaluation as a Markdown table, one row per environment and an overall row."""
    rows = ["| environment | episodes | avg. episode length | success % | collisions | SPL | RC accuracy % |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in report["environments"] + [report["overall"]]:
        rc = "–" if r["rc_accuracy_pct"] is None else f"{r['rc_accuracy_pct']:.1f}"
        name = f"**{r['env']}**" if r["env"] == "overall" else r["env"]
        rows.append(f"| {name} | {r['episodes']} | {r['episode_length']:.2f} | {r['success_pct']:.1f} | "
                    f"{r['collisions']:.2f} | {r['spl']:.3f} | {rc} |")
    if report["model"] == "random":
        title = "random walk (uniform actions)"
    else:
        policy = "greedy" if report["greedy"] else "sampled"
        title = f"{report['model']} after {report['steps']} steps, {policy} actions"
    table = f"{title}, seed {report['seed']}, t_lm {report['max_steps']}\n\n" + "\n".join(rows) + "\n"
    if "by_distance" in report["overall"]:  # reports kept before the breakdown have none
        table += "\n" + distance_table(report)
    if any(r.get("attention") for r in report["environments"]):
        table += "\n" + attention_table(report)
    return table


def attention_table(report: dict) -> str:
    """MERLIN's attention per environment: each expert's mean weight and first-choice share."""
    n = len(next(r["attention"] for r in report["environments"] if r["attention"])["mean_weight"])
    header = ["environment"] + [f"expert {i + 1}" for i in range(n)]
    rows = [dict(zip(header, [r["env"], *(f"{w:.2f} ({c:.0f}%)" for w, c in
                                          zip(r["attention"]["mean_weight"], r["attention"]["first_choice_pct"]))]))
            for r in report["environments"]]
    return ("Attention: mean weight of each expert over every step (share of steps it weighs most)\n\n"
            + markdown(header, rows))


#: ``gridnav evaluate``'s default number of episodes: a report of another number is named for it.
DEFAULT_EPISODES = 1000

#: What makes two evaluations of a run the same report (:func:`report_identity`).
IDENTITY = ("steps", "files", "episodes", "greedy", "seed", "max_steps")


def _file_identity(path: str) -> str:
    return path if is_url(path) else str(Path(path).resolve())


def report_identity(report: dict) -> dict:
    """The checkpoint's step, the files, the episodes, greedy or sampled, the seed and the
    step limit of an evaluation report: two reports that agree on these hold the same figures."""
    return {"steps": report.get("steps"), "files": [_file_identity(e["file"]) for e in report["environments"]],
            "episodes": report["overall"]["episodes"], "greedy": report["greedy"], "seed": report["seed"],
            "max_steps": report["max_steps"]}


def planned_identity(run, data=None, *, episodes: int = DEFAULT_EPISODES, greedy: bool = False, seed: int = 0,
                     max_steps: int | None = None) -> dict:
    """:func:`report_identity` of the evaluation :func:`evaluate` would make, known before it runs."""
    checkpoint = load_checkpoint(run)
    config = saved_config(checkpoint["config"], str(Path(run) / "checkpoint.pt"))
    training = [_file_identity(f) for f in locate_data(config.data, run)]
    return {"steps": int(checkpoint["step"]), "files": [_file_identity(str(f)) for f in data] if data else training,
            "episodes": episodes, "greedy": greedy, "seed": seed, "max_steps": max_steps or config.max_steps,
            "_training": training, "_t_lm": config.max_steps}  # the run's own files and t_lm: the defaults


def _kept_identity(json_path: Path) -> dict | None:
    """The identity of the report at ``json_path``; None when it cannot be read as a report."""
    try:
        return report_identity(json.loads(json_path.read_text()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _differences(kept: dict | None, planned: dict) -> str:
    if kept is None:
        return "a file that is not a gridnav evaluation report"
    names = {"steps": "checkpoint step", "files": "files", "episodes": "episodes", "greedy": "greedy",
             "seed": "seed", "max_steps": "step limit"}
    return ", ".join(f"{names[k]} {kept[k] if k != 'files' else ' '.join(Path(f).name for f in kept[k])}"
                     for k in IDENTITY if kept[k] != planned[k])


def report_path(run, planned: dict, out=None, *, replace: bool = False) -> tuple[Path, str]:
    """Where ``gridnav evaluate`` writes a report (the stem; .json and .md are written) and a
    note of what that does to the reports already there. A report is never silently replaced
    by one of other figures: ``out`` (or the default) is replaced only when it holds the same
    evaluation (:func:`report_identity`) or with ``replace``. The default is
    ``RUN/evaluation``, named for the options that differ from evaluate's defaults
    (``-episodes40``, ``-greedy``, ``-seed3``, ``-maxsteps100``, ``-on-NAME+NAME`` for other
    files) and, when that name holds another checkpoint's report, ``-stepN`` besides."""
    planned_key = {k: planned[k] for k in IDENTITY}
    if out is not None:
        candidates = [Path(out)]
    else:
        parts = []
        if planned["episodes"] != DEFAULT_EPISODES:
            parts.append(f"episodes{planned['episodes']}")
        if planned["greedy"]:
            parts.append("greedy")
        if planned["seed"]:
            parts.append(f"seed{planned['seed']}")
        if planned["max_steps"] != planned["_t_lm"]:
            parts.append(f"maxsteps{planned['max_steps']}")
        if planned["files"] != planned["_training"]:
            import hashlib

            names = "+".join(Path(f).stem for f in planned["files"]).replace(".", "_")  # no suffix in the stem
            parts.append("on-" + (names if len(names) <= 60 and "/" not in names else
                                  hashlib.sha256("\n".join(planned["files"]).encode()).hexdigest()[:12]))
        stem = Path(run) / "-".join(["evaluation", *parts])
        candidates = [stem, stem.with_name(f"{stem.name}-step{planned['steps']}")]
    taken = []
    for stem in candidates:
        json_path, md_path = stem.with_suffix(".json"), stem.with_suffix(".md")
        if not json_path.exists() and not md_path.exists():
            return stem, ("" if not taken else f" (beside {taken[0][0].with_suffix('.md')}, which holds another "
                                                f"evaluation: {taken[0][1]})")
        kept = _kept_identity(json_path)
        if kept == planned_key:
            return stem, " (replacing the same evaluation made before)"
        if replace:
            return stem, f" (replacing, as --replace asked, a report of {_differences(kept, planned_key)})"
        taken.append((stem, _differences(kept, planned_key)))
    stem, differs = taken[-1]
    hint = "another --out" if out is not None else "--out REPORT for another path"
    raise GridnavError(f"{stem.with_suffix('.json')}: holds another evaluation ({differs}); pass --replace to "
                       f"replace it, or {hint}")


def write_report(report: dict, out: Path):
    """``out``.json and ``out``.md, each written atomically."""
    out = Path(out)
    with atomic_outputs([out.with_suffix(".json"), out.with_suffix(".md")]) as (json_tmp, md_tmp):
        json_tmp.write_text(json.dumps(report, indent=2))
        md_tmp.write_text(markdown_table(report))
