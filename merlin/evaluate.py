"""``gridnav evaluate``: a trained run on grid files, measured the way the paper reports it.

Per environment and overall (the mean over environments): average episode length (every
episode, capped at t_lm), success %, collisions per episode, SPL (the mean over episodes of
success · shortest / max(length, shortest)), and for MERLIN the room classifier's accuracy
over every step. Episodes are split equally across the environments; the i-th file is
taken to be the i-th training environment (its room label, and its fixed targets when the
run was trained with ``targets``), so files other than the training files, such as a
noisier rendering of the same scenes, are evaluated in order. A zhu2017 model with one
shared head uses no environment label and can be evaluated on any number of files (an
Expert_i on every environment, as in the paper's tables).
"""

import json
from pathlib import Path

import numpy as np
import torch

from gridnav.errors import GridnavError

from .trainer import build_model, images, load_checkpoint


def load_run(run):
    """(config, model in eval mode, step) of the checkpoint in a run folder."""
    from merlin.config import config_from_dict

    checkpoint = load_checkpoint(run)
    config = config_from_dict(checkpoint["config"], str(Path(run) / "checkpoint.pt"))
    model = build_model(config, len(config.data))
    model.load_state_dict(checkpoint["model"])
    model.eval()
    return config, model, int(checkpoint["step"])


def evaluate(run, data=None, *, episodes: int = 1000, greedy: bool = False, seed: int = 0,
             max_steps: int | None = None) -> dict:
    """Evaluate the checkpoint in ``run`` on ``data`` (default: its training files)."""
    from gridnav.env import GridNavEnv, Rewards

    config, model, step = load_run(run)
    data = list(data or config.data)
    labelled = config.model == "merlin" or config.zhu_heads == "per-env"  # uses the environment index
    if labelled and len(data) != len(config.data):
        raise GridnavError(f"{run} was trained on {len(config.data)} environments but {len(data)} files were given; "
                           f"pass one file per training environment, in the training order")
    torch.manual_seed(seed)
    torch.set_num_threads(1)
    targets = config.targets if len(data) == len(config.data) else None
    env = GridNavEnv(data, image_size=config.image_size, max_steps=max_steps or config.max_steps,
                     rewards=Rewards(config.p_stp, config.p_cr, config.r_ter, config.p_ter), targets=targets)
    n_envs = len(data)
    per_env = [episodes // n_envs + (1 if e < episodes % n_envs else 0) for e in range(n_envs)]
    rng = np.random.default_rng(seed)
    results = []
    with torch.no_grad():
        for e, count in enumerate(per_env):
            lengths, successes, collisions, spl, rc_right, rc_steps = [], [], [], [], 0, 0
            for _ in range(count):
                obs, info = env.reset(seed=int(rng.integers(2**31)), options={"env_index": e})
                code = model.encode_target(images(obs["target"][None]))
                room = torch.tensor([e])
                while True:
                    out = model(images(obs["current"][None]), env_index=room, target_code=code)
                    if "room_logits" in out:
                        rc_right += int(out["room_logits"].argmax(1)[0] == e)
                        rc_steps += 1
                    policy = out["policy"][0]
                    action = int(policy.argmax()) if greedy else int(torch.multinomial(policy, 1))
                    obs, _, terminated, truncated, info = env.step(action)
                    if terminated or truncated:
                        break
                lengths.append(info["steps"])
                successes.append(terminated)
                collisions.append(info["collisions"])
                shortest = info["shortest_path"]
                spl.append(terminated * shortest / max(info["steps"], shortest))
            results.append({
                "env": env.environments[e].name, "file": str(data[e]), "episodes": count,
                "episode_length": float(np.mean(lengths)), "success_pct": 100 * float(np.mean(successes)),
                "collisions": float(np.mean(collisions)), "spl": float(np.mean(spl)),
                "rc_accuracy_pct": 100 * rc_right / rc_steps if rc_steps else None,
            })
    overall = {key: float(np.mean([r[key] for r in results])) for key in
               ("episode_length", "success_pct", "collisions", "spl")}
    rc = [r["rc_accuracy_pct"] for r in results if r["rc_accuracy_pct"] is not None]
    overall.update(env="overall", file="", episodes=int(sum(per_env)),
                   rc_accuracy_pct=float(np.mean(rc)) if rc else None)
    return {"run": str(run), "model": config.model, "steps": step, "greedy": greedy, "seed": seed,
            "max_steps": max_steps or config.max_steps, "environments": results, "overall": overall}


def markdown_table(report: dict) -> str:
    """The evaluation as a Markdown table, one row per environment and an overall row."""
    rows = ["| environment | episodes | avg. episode length | success % | collisions | SPL | RC accuracy % |",
            "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in report["environments"] + [report["overall"]]:
        rc = "–" if r["rc_accuracy_pct"] is None else f"{r['rc_accuracy_pct']:.1f}"
        name = f"**{r['env']}**" if r["env"] == "overall" else r["env"]
        rows.append(f"| {name} | {r['episodes']} | {r['episode_length']:.2f} | {r['success_pct']:.1f} | "
                    f"{r['collisions']:.2f} | {r['spl']:.3f} | {rc} |")
    policy = "greedy" if report["greedy"] else "sampled"
    return (f"{report['model']} after {report['steps']} steps, {policy} actions, seed {report['seed']}, "
            f"t_lm {report['max_steps']}\n\n" + "\n".join(rows) + "\n")


def write_report(report: dict, out: Path):
    """``out``.json and ``out``.md, each written atomically."""
    from gridnav.dataset import atomic_output

    out = Path(out)
    with atomic_output(out.with_suffix(".json")) as tmp:
        tmp.write_text(json.dumps(report, indent=2))
    with atomic_output(out.with_suffix(".md")) as tmp:
        tmp.write_text(markdown_table(report))
