"""The levers on S-MDP training time, each measured against the default step in one process (issue #13).

    python benchmarks/train_levers.py                 # JSON to benchmarks/results/train_levers.json
    python benchmarks/train_levers.py --threads 2 --rounds 7

One cell per lever, all on the same fresh 7 × 4×200 hopper-sized ensemble and the same rows, the
cells alternating round by round (so that a shared machine's load falls on all of them alike);
each cell's time is the median over rounds of the per-round median step. Reported per cell: ms per
step and µs per sample (rows × members), both relative to the default step (batch 256, PyTorch's
default Adam):

- ``fused Adam``: ``torch.optim.Adam(fused=True)`` (``TrainConfig.fused_adam``);
- ``batch 1024`` / ``batch 4096``, fused Adam: per-sample cost of larger steps;
- ``torch.compile``: the loss forward compiled (inductor), backward and fused Adam as usual, at batch
  256 and 1024;
- ``holdout evaluation``: one evaluation of the 5000-row holdout, as ``fit_ensemble`` runs after
  each epoch, in units of default steps.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_info, write_result  # noqa: E402

from torchrl_bies.models.ensemble import GaussianEnsemble  # noqa: E402
from torchrl_bies.runtime import flush_denormals  # noqa: E402


def _cell(batch: int, fused: bool, compiled: bool, x, y, seed: int = 0):
    torch.manual_seed(seed)
    model = GaussianEnsemble(11, 3)
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, **({"fused": True} if fused else {}))
    loss_fn = torch.compile(model.nll_loss) if compiled else model.nll_loss
    gen = torch.Generator().manual_seed(seed)
    n = x.shape[0]

    def step():
        idx = torch.randint(n, (model.num_members, batch), generator=gen)
        loss, _ = loss_fn(x[idx], y[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return model, step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=10, help="steps per cell and round")
    parser.add_argument("--no-compile", action="store_true", help="leave out the torch.compile cell")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "train_levers.json"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    flush_denormals()
    gen = torch.Generator().manual_seed(0)
    x, y = torch.randn(200_000, 14, generator=gen), torch.randn(200_000, 12, generator=gen)
    specs = {"default (batch 256)": (256, False, False), "fused Adam": (256, True, False),
             "batch 1024, fused Adam": (1024, True, False), "batch 4096, fused Adam": (4096, True, False)}
    if not args.no_compile:
        specs["torch.compile, fused Adam"] = (256, True, True)
        specs["batch 1024, torch.compile, fused Adam"] = (1024, True, True)
    cells = {name: _cell(*spec, x, y) for name, spec in specs.items()}
    hold_x, hold_y = x[:5000], y[:5000]
    eval_model = cells["default (batch 256)"][0]
    for _, step in cells.values():  # warm-up (compiles)
        for _ in range(3):
            step()
    per_round = {name: [] for name in [*cells, "holdout evaluation"]}
    for _ in range(args.rounds):
        for name, (_, step) in cells.items():
            times = []
            for _ in range(args.steps):
                t = time.perf_counter()
                step()
                times.append(time.perf_counter() - t)
            per_round[name].append(statistics.median(times))
        times = []
        for _ in range(3):
            t = time.perf_counter()
            eval_model.mse(hold_x, hold_y)
            times.append(time.perf_counter() - t)
        per_round["holdout evaluation"].append(statistics.median(times))
    ms = {name: 1e3 * statistics.median(v) for name, v in per_round.items()}
    base = ms["default (batch 256)"]
    result = machine_info(torch.device("cpu"))
    result.update({"threads": args.threads, "rounds": args.rounds, "steps": args.steps,
                   "loadavg": os.getloadavg()[0], "cells": {}})
    print(f"{'lever':<38} {'ms/step':>8} {'x default':>10} {'µs/sample':>10} {'x default':>10}")
    for name, t in ms.items():
        batch = specs[name][0] if name in specs else None
        cell = {"ms_per_step": t, "step_ratio": t / base}
        if batch:
            cell["us_per_sample"] = t * 1e3 / (batch * 7)
            cell["sample_ratio"] = cell["us_per_sample"] / (base * 1e3 / (256 * 7))
        result["cells"][name] = cell
        print(f"{name:<38} {t:>8.2f} {t / base:>10.2f} "
              + (f"{cell['us_per_sample']:>10.2f} {cell['sample_ratio']:>10.2f}" if batch else ""))
    write_result(result, args.out)


if __name__ == "__main__":
    main()
