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
- ``fused step``: ``TrainConfig.step="fused"`` (:mod:`torchrl_bies.models.fused_step`: hand-written
  gradients over one flat buffer, bias folded into the matmuls, no allocation per step), fused Adam, at
  batch 256 and 1024: the old and new steps of issue #45 side by side;
- ``fused step, bfloat16 matmuls``: the fused step with ``matmul_dtype=torch.bfloat16``
  (``TrainConfig.matmul_dtype``: mixed precision, float32 weights and Adam), at batch 256;
- ``matmuls alone``: the batch-256 step's 14 batched matmuls (5 forward, 5 weight gradients, 4 input
  gradients) on the same shapes and nothing else: the floor any implementation of the step pays, so
  ``fused step / matmuls alone`` is what the rest of the step (activations, loss, Adam, the gather) costs;
- ``holdout evaluation``: one evaluation of the 5000-row holdout, as ``fit_ensemble`` runs after
  each epoch, in units of default steps.

Each cell reports wall time and CPU time (``time.process_time``: at one thread beside other jobs it
leaves out the time the process waited for a core, though not what their cache traffic costs it).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, installed or not
sys.path.insert(0, str(Path(__file__).parent))
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch

from common import bmm_peak_gflops, machine_info, write_result  # noqa: E402
from rollout import ensemble_flops  # noqa: E402

from torchrl_bies.models.ensemble import GaussianEnsemble  # noqa: E402
from torchrl_bies.models.fused_step import FusedTrainStep  # noqa: E402
from torchrl_bies.runtime import flush_denormals  # noqa: E402


def _cell(batch: int, fused: bool, compiled: bool, x, y, seed: int = 0, step_kind: str = "autograd",
          matmul_dtype: torch.dtype | None = None):
    torch.manual_seed(seed)
    model = GaussianEnsemble(11, 3)
    model.train()
    gen = torch.Generator().manual_seed(seed)
    n = x.shape[0]
    if step_kind == "fused":
        model.set_input_stats(x)
        fused_step = FusedTrainStep(model, lr=1e-3, fused_adam=fused, matmul_dtype=matmul_dtype)
        table = fused_step.table(x, y)

        def step():
            fused_step(table, torch.randint(n, (model.num_members, batch), generator=gen))
        return model, step
    opt = torch.optim.Adam(model.parameters(), lr=1e-3, **({"fused": True} if fused else {}))
    loss_fn = torch.compile(model.nll_loss) if compiled else model.nll_loss

    def step():
        idx = torch.randint(n, (model.num_members, batch), generator=gen)
        loss, _ = loss_fn(x[idx], y[idx])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    return model, step


def _matmuls(model: GaussianEnsemble, batch: int):
    """The 14 batched matmuls of one training step at ``model``'s shapes (forward, weight and input
    gradients), on fresh operands: what no implementation of the step avoids."""
    E = model.num_members
    shapes = [(lin.weight.shape[1], lin.weight.shape[2]) for lin in [*model.layers, model.head]]
    w = [torch.randn(E, i, o) for i, o in shapes]
    h = [torch.randn(E, batch, i) for i, _ in shapes]
    g = [torch.randn(E, batch, o) for _, o in shapes]
    out = [torch.empty(E, i, o) for i, o in shapes]

    def step():
        for hi, wi in zip(h, w):
            torch.bmm(hi, wi)
        for hi, gi, oi in zip(h, g, out):
            torch.bmm(hi.transpose(1, 2), gi, out=oi)
        for gi, wi in zip(g[1:], w[1:]):
            torch.bmm(gi, wi.transpose(1, 2))
    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=10, help="steps per cell and round")
    parser.add_argument("--no-compile", action="store_true", help="leave out the torch.compile cell")
    parser.add_argument("--peak", action="store_true", help="also measure the bmm peak and each cell's fraction of it")
    parser.add_argument("--load", default=None, help="what else ran on the machine (recorded in the JSON)")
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
    fused_specs = {"fused step (batch 256)": (256, True, False), "fused step, batch 1024": (1024, True, False)}
    cells = {name: _cell(*spec, x, y) for name, spec in specs.items()}
    cells.update({name: _cell(*spec, x, y, step_kind="fused") for name, spec in fused_specs.items()})
    specs.update(fused_specs)
    cells["fused step, bfloat16 matmuls"] = _cell(256, True, False, x, y, step_kind="fused",
                                                  matmul_dtype=torch.bfloat16)
    specs["fused step, bfloat16 matmuls"] = (256, True, False)
    cells["matmuls alone (batch 256)"] = (None, _matmuls(cells["default (batch 256)"][0], 256))
    specs["matmuls alone (batch 256)"] = (256, False, False)
    hold_x, hold_y = x[:5000], y[:5000]
    eval_model = cells["default (batch 256)"][0]
    for _, step in cells.values():  # warm-up (compiles)
        for _ in range(3):
            step()
    per_round = {name: [] for name in [*cells, "holdout evaluation"]}
    cpu_round = {name: [] for name in per_round}
    for _ in range(args.rounds):
        for name, (_, step) in cells.items():
            times, cpu = [], []
            for _ in range(args.steps):
                t, c = time.perf_counter(), time.process_time()
                step()
                times.append(time.perf_counter() - t)
                cpu.append(time.process_time() - c)
            per_round[name].append(statistics.median(times))
            cpu_round[name].append(statistics.median(cpu))
        times, cpu = [], []
        for _ in range(3):
            t, c = time.perf_counter(), time.process_time()
            eval_model.mse(hold_x, hold_y)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        per_round["holdout evaluation"].append(statistics.median(times))
        cpu_round["holdout evaluation"].append(statistics.median(cpu))
    ms = {name: 1e3 * statistics.median(v) for name, v in per_round.items()}
    cpu_ms = {name: 1e3 * statistics.median(v) for name, v in cpu_round.items()}
    base, cpu_base = ms["default (batch 256)"], cpu_ms["default (batch 256)"]
    result = machine_info(torch.device("cpu"))
    result.update({"threads": args.threads, "rounds": args.rounds, "steps": args.steps,
                   "loadavg": os.getloadavg()[0], "load": args.load or "", "cells": {}})
    peak = None
    if args.peak:
        peak = max(bmm_peak_gflops(torch.device("cpu")).values())
        result["bmm_peak_gflops"] = peak
        # the bfloat16 cell's fraction is of the float32 peak (the step's float32 FLOPs per second); this is
        # the ceiling of its own kernels
        result["bmm_peak_gflops_bfloat16"] = max(bmm_peak_gflops(torch.device("cpu"), dtype=torch.bfloat16).values())
    flops_256 = 3 * ensemble_flops(eval_model, 256)
    print(f"{'lever':<38} {'ms/step':>8} {'x default':>10} {'µs/sample':>10} {'x default':>10} {'CPU ms':>8} "
          f"{'x default':>10}" + ("  of peak" if peak else ""))
    for name, t in ms.items():
        batch = specs[name][0] if name in specs else None
        cell = {"ms_per_step": t, "step_ratio": t / base, "cpu_ms_per_step": cpu_ms[name],
                "cpu_step_ratio": cpu_ms[name] / cpu_base}
        if batch:
            cell["us_per_sample"] = t * 1e3 / (batch * 7)
            cell["sample_ratio"] = cell["us_per_sample"] / (base * 1e3 / (256 * 7))
        if peak and batch:  # forward + backward ~ 3x the forward FLOPs, as benchmarks/train.py counts
            cell["fraction_of_peak"] = flops_256 * batch / 256 / (t / 1e3) / 1e9 / peak
        result["cells"][name] = cell
        print(f"{name:<38} {t:>8.2f} {t / base:>10.2f} "
              + (f"{cell['us_per_sample']:>10.2f} {cell['sample_ratio']:>10.2f}" if batch else " " * 22)
              + f" {cpu_ms[name]:>8.2f} {cell['cpu_step_ratio']:>10.2f}"
              + (f" {100 * cell['fraction_of_peak']:>7.0f} %" if "fraction_of_peak" in cell else ""))
    write_result(result, args.out)


if __name__ == "__main__":
    main()
