"""What bounds the S-MDP training step below 70 % of the bmm peak (issue #45, item 2).

    python benchmarks/train_profile.py --threads 2      # JSON to benchmarks/results/train_profile.json

One process, the fused step (``TrainConfig.step="fused"``, fused Adam) of a fresh 7 × 4×200 hopper-sized
ensemble at batch 256, as ``benchmarks/train_levers.py`` builds it. Cells timed alternating, round by round
(median over rounds of the per-round median):

- ``step``: one whole step (gather, forward, loss, closed-form gradients, Adam);
- ``gradients``: the step without Adam (:meth:`FusedTrainStep.gradients`);
- ``adam``: Adam alone (``optimizer.step()`` on the step's flat buffers);
- ``adam, caches evicted``: the same, each call after a pass over a 64 MB buffer (not timed), so its state
  comes from memory;
- ``matmuls alone``: the step's 14 batched matmuls on fresh operands of the same shapes;
- ``SiLU passes``: the three hidden layers' SiLU and its backward (``aten::silu``, ``aten::silu_backward``) on
  buffers of the step's shapes, as the step calls them;
- ``stream add``: ``torch.add(a, b, out=c)`` over three buffers of the parameters' size, the machine's
  bandwidth at the working set Adam sees. Adam must read the parameters, their gradients and both moments
  and write back three of them: 7 × 4 bytes per parameter, so its floor is ``7/3`` of this cell.

Adam inside the step costs more than alone (Adam and the gradient pass each evict what the other reads): it
is read as ``step − gradients``. Then 20 steps under torch's profiler, self CPU time per op. Reported: each part's
share, the step's fraction of the bmm peak (``[7, B, 200] × [7, 200, 200]``, float32, measured here), and
bounds on that fraction, each the step with everything but the named parts free: the matmuls alone; the
matmuls and Adam at its memory floor; the same with the matmuls at the peak; the eager kernels no step of this
model leaves out, the matmuls, the SiLU passes and Adam at its best (alone, its state in the caches); and the
same with Adam as it runs in the step. With the first of the last two, the time the rest of the step (the
gather, the loss and its log-variance bounds, their gradients) may take at 70 % of the peak, and what it takes.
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
from es_profile import print_top, summarise  # noqa: E402
from rollout import ensemble_flops  # noqa: E402
from train_levers import _matmuls  # noqa: E402

from torchrl_bies.models.ensemble import GaussianEnsemble  # noqa: E402
from torchrl_bies.models.fused_step import FusedTrainStep  # noqa: E402
from torchrl_bies.runtime import flush_denormals  # noqa: E402

#: bytes Adam moves per parameter: reads θ, g, m, v; writes θ, m, v (float32)
ADAM_BYTES_PER_PARAM = 7 * 4


def bounds(flop: float, peak_gflops: float, step_ms: float, matmul_ms: float, adam_floor_ms: float) -> dict:
    """The step's fraction of the bmm peak and the two bounds on it (see the module docstring).

    >>> b = bounds(1.4e9, 320.0, 7.8, 5.3, 0.9)
    >>> round(b["step"], 3), round(b["matmuls_and_adam_floor"], 3), round(b["peak_matmuls_and_adam_floor"], 3)
    (0.561, 0.706, 0.829)
    """
    frac = lambda ms: flop / (ms / 1e3) / 1e9 / peak_gflops  # noqa: E731
    at_peak_ms = flop / (peak_gflops * 1e9) * 1e3
    return {"step": frac(step_ms), "matmuls_alone": frac(matmul_ms),
            "matmuls_and_adam_floor": frac(matmul_ms + adam_floor_ms),
            "peak_matmuls_and_adam_floor": frac(at_peak_ms + adam_floor_ms)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--steps", type=int, default=10, help="calls per cell and round")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--load", default=None, help="what else ran on the machine (recorded in the JSON)")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "train_profile.json"))
    args = parser.parse_args()
    if args.threads < 1 or args.rounds < 1 or args.steps < 1 or args.batch < 1:
        parser.error("--threads, --rounds, --steps and --batch must be positive")
    torch.set_num_threads(args.threads)
    flush_denormals()
    load = [os.getloadavg()[0]]
    gen = torch.Generator().manual_seed(0)
    x, y = torch.randn(200_000, 14, generator=gen), torch.randn(200_000, 12, generator=gen)
    torch.manual_seed(0)
    model = GaussianEnsemble(11, 3)  # hopper's sizes, as train_levers.py's cells
    model.train()
    model.set_input_stats(x)
    fused = FusedTrainStep(model, lr=1e-3, fused_adam=True)
    table = fused.table(x, y)
    E, n = model.num_members, x.shape[0]
    rows = torch.randint(n, (E, args.batch), generator=gen)
    params = fused.flat.numel()
    a, b, c = (torch.randn(params) for _ in range(3))
    hidden = [lin.weight.shape[2] for lin in model.layers]
    pre = [torch.randn(E, args.batch, h) for h in hidden]
    act, grad_in = [torch.empty_like(p) for p in pre], [torch.empty_like(p) for p in pre]

    def silu_passes():
        for p, o in zip(pre, act):
            torch.ops.aten.silu.out(p, out=o)
        for p, o, g in zip(pre, act, grad_in):
            torch.ops.aten.silu_backward.grad_input(o, p, grad_input=g)
    cells = {
        "step": lambda: fused(table, rows),
        "gradients": lambda: fused.gradients(table, rows),
        "adam": fused.optimizer.step,
        "adam, caches evicted": fused.optimizer.step,
        "matmuls alone": _matmuls(model, args.batch),
        "SiLU passes": silu_passes,
        "stream add": lambda: torch.add(a, b, out=c),
    }
    for fn in cells.values():  # warm-up (Adam's state, the buffers)
        for _ in range(3):
            fn()
    evict = torch.zeros(16 * 2 ** 20)  # 64 MB, twice the L3 of the machines here
    per_round = {name: [] for name in cells}
    for _ in range(args.rounds):
        for name, fn in cells.items():
            times = []
            for _ in range(args.steps):
                if name == "adam, caches evicted":
                    evict.add_(1.0)
                t = time.perf_counter()
                fn()
                times.append(time.perf_counter() - t)
            per_round[name].append(statistics.median(times))
    ms = {name: 1e3 * statistics.median(v) for name, v in per_round.items()}
    from torch.profiler import ProfilerActivity, profile
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(20):
            fused(table, rows)
    ops = {e.key: {"self_s": e.self_cpu_time_total / 1e6, "calls": e.count} for e in prof.key_averages()}
    load.append(os.getloadavg()[0])
    peak = max(bmm_peak_gflops(torch.device("cpu")).values())
    flop = 3 * ensemble_flops(model, args.batch)  # forward + backward ~ 3x the forward, as train_levers.py counts
    bandwidth = 3 * params * 4 / (ms["stream add"] / 1e3) / 1e9  # GB/s
    adam_floor_ms = params * ADAM_BYTES_PER_PARAM / (bandwidth * 1e9) * 1e3
    adam_in_step_ms = ms["step"] - ms["gradients"]
    frac = bounds(flop, peak, ms["step"], ms["matmuls alone"], adam_floor_ms)
    eager_ms = ms["matmuls alone"] + ms["SiLU passes"] + ms["adam"]
    frac["eager_floor"] = flop / (eager_ms / 1e3) / 1e9 / peak
    frac["eager_floor_adam_in_step"] = flop / ((eager_ms - ms["adam"] + adam_in_step_ms) / 1e3) / 1e9 / peak
    target_ms = flop / (0.70 * peak * 1e9) * 1e3
    rest = {"allowed_at_70_ms": target_ms - eager_ms,
            "measured_ms": ms["step"] - (ms["matmuls alone"] + ms["SiLU passes"] + adam_in_step_ms),
            "adam_cache_misses_ms": adam_in_step_ms - ms["adam"], "target_ms": target_ms}
    summary = summarise(ops, top=14)
    adam_ops = ("aten::_fused_adam_", "Optimizer.step#Adam.step")
    shares = {"matmuls": summary["matmul_share"],
              "adam": sum(v["self_s"] for k, v in ops.items() if k in adam_ops) / summary["total_self_s"]}
    shares["rest"] = 1.0 - shares["matmuls"] - shares["adam"]
    result = machine_info(torch.device("cpu"))
    result.update({"threads": args.threads, "rounds": args.rounds, "steps": args.steps, "batch": args.batch,
                   "loadavg_1min": load, "load": args.load or "", "date": time.strftime("%Y-%m-%d %H:%M"),
                   "params": params, "flop_per_step": flop, "bmm_peak_gflops": peak, "ms": ms,
                   "stream_gb_per_s": bandwidth, "adam_floor_ms": adam_floor_ms,
                   "adam_in_step_ms": adam_in_step_ms, "rest": rest, "fraction_of_peak": frac,
                   "profile_shares": shares, "profile_top": summary["top"]})
    print(f"{result['machine']}, torch threads {args.threads}, batch {args.batch}, {params:,} parameters; "
          f"bmm peak {peak:.0f} GFLOP/s; stream {bandwidth:.1f} GB/s")
    for name, t in ms.items():
        print(f"  {name:<14} {t:7.3f} ms")
    print(f"  Adam's memory floor {adam_floor_ms:.3f} ms; Adam in the step (step - gradients) {adam_in_step_ms:.3f} ms")
    for name, f in frac.items():
        print(f"  fraction of peak, {name:<28} {100 * f:5.1f} %")
    print(f"  at 70 % the step takes {target_ms:.2f} ms: the rest may take {rest['allowed_at_70_ms']:.2f} ms, "
          f"takes {rest['measured_ms']:.2f} ms; Adam and the gradients together cost {rest['adam_cache_misses_ms']:.2f} ms more than apart")
    print_top(summary["top"])
    write_result(result, args.out)


if __name__ == "__main__":
    main()
