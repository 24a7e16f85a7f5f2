"""Pairs/s of the imitation loop (``pretrain_samples``, ``tools/imitation_bound.py``) beside the
compute bound, and beside another revision's loop in the same run.

    python tools/bench_imitation.py [--updates 60] [--batch 256] [--shares 1,4] [--against REV]
                                    [--set hidden=256 ...]

MERLIN's network of ``configs/random-targets.toml`` on the four rooms as ``tools/bench_train.py``
renders them; each row times ``--updates`` imitation updates after 5 of warm-up, split into
drawing the batch (the sampler: rooms, starts, views, next-best actions) and the update (forward
over both views, the loss, backward, the optimiser step), in a fresh process on all the cores.
``--shares`` times this checkout's loop at each number of pairs per drawn view
(``pretrain_share``: the extractor then runs on about 2 x batch / K views an update).
``--against REV`` runs the same timing with the loop of git revision REV (a temporary worktree)
first, so that a change is measured beside the figure before it, on the same data and machine.
Beside the rate: the FLOPs of one pair with its own two views (forward over both and backward,
``torch.utils.flop_counter``), the bound that puts on pairs/s given the large-matmul rate
measured at the start, and the share of it reached; a row with share K > 1 runs the extractor
on fewer views than that pair's count assumes, so it can pass 100%.
"""

import argparse
import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

#: What each row's subprocess runs (in the checkout or worktree it imports merlin from): the
#: loop's timings as JSON. Revisions before the fused optimiser fall back to their plain Adam.
_TIMING = r"""
import json, sys, time
import numpy as np, torch
from merlin.config import config_with_options
from merlin.models import build_model
import merlin.pretrain as pretrain

files, updates, batch, options, share = json.loads(sys.argv[1])
config = config_with_options(sys.argv[2], {"data": files} | options)
from gridnav.env import load_environments
environments = load_environments(files, config.image_size)
torch.manual_seed(0)
model = build_model(config, len(files))
optimizer = (pretrain.imitation_optimizer(model, 1e-3) if hasattr(pretrain, "imitation_optimizer")
             else torch.optim.Adam(model.parameters(), lr=1e-3))
draw = (pretrain.pair_sampler(environments, batch, np.random.default_rng(0)) if share == 1
        else pretrain.pair_sampler(environments, batch, np.random.default_rng(0), share=share))
drawing = updating = 0.0
for i in range(5 + updates):
    started = time.perf_counter()
    batch_ = draw()
    drawn = time.perf_counter()
    pretrain.imitation_step(model, optimizer, lambda: batch_, "cpu")
    done = time.perf_counter()
    if i >= 5:
        drawing, updating = drawing + drawn - started, updating + done - drawn
print(json.dumps({"draw_ms": 1000 * drawing / updates, "update_ms": 1000 * updating / updates,
                  "pairs_per_s": batch * updates / (drawing + updating)}))
"""


def timing(where: Path, files, updates: int, batch: int, options: dict, share: int = 1) -> dict:
    done = subprocess.run([sys.executable, "-c", _TIMING, json.dumps([files, updates, batch, options, share]),
                           str(ROOT / "configs" / "random-targets.toml")], cwd=where,
                          env=os.environ | {"PYTHONPATH": str(where)}, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"the imitation loop of {where} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--shares", default="1", help="pairs per drawn view, one row each (e.g. 1,4)")
    parser.add_argument("--against", metavar="REV", help="also time the imitation loop of git revision REV")
    parser.add_argument("--set", action="append", default=[], metavar="OPTION=VALUE",
                        help="a training option of the network over the recipe's, e.g. hidden=256 (repeatable)")
    parser.add_argument("--data", type=Path, default=ROOT / "runs" / "bench_train_data")
    args = parser.parse_args()
    from bench_train import four_rooms, matmul_rate, revision_worktree
    from imitation_bound import flops_per_sample, set_options

    options = set_options(parser, args.set)

    files = [str(f) for f in four_rooms(args.data, echo=lambda *_: None)]
    peak, flops = matmul_rate(), flops_per_sample(options, len(files))
    print(f"large-matmul rate: {peak / 1e9:.0f} GFLOP/s; one pair: {flops / 1e6:.1f} MFLOP "
          f"(bound: {peak / flops:,.0f} pairs/s); batch {args.batch}, {args.updates} updates a row")
    print(f"{'loop':<28} {'draw ms':>8} {'update ms':>10} {'pairs/s':>8} {'of the bound':>13}")
    with contextlib.ExitStack() as stack:
        rows = []
        if args.against:
            rows.append((f"@ {args.against}", stack.enter_context(revision_worktree(args.against)), 1))
        rows += [(f"this checkout, share {k}", ROOT, int(k)) for k in args.shares.split(",")]
        for label, where, share in rows:
            t = timing(where, files, args.updates, args.batch, options, share)
            print(f"{label:<28} {t['draw_ms']:>8.1f} {t['update_ms']:>10.1f} {t['pairs_per_s']:>8,.0f} "
                  f"{t['pairs_per_s'] * flops / peak:>13.0%}", flush=True)


if __name__ == "__main__":
    main()
