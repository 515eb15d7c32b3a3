"""Shared benchmark helpers: timing with medians and the machine's batched-matmul peak."""
from __future__ import annotations

import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's package, installed or not
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch

__all__ = ["median_time", "alternating_medians", "bmm_peak_gflops", "machine_info"]


def _call_time(fn, device: torch.device) -> float:
    """Wall time of one ``fn()`` (CUDA-synchronised)."""
    if device.type == "cuda":
        torch.cuda.synchronize()
    t = time.perf_counter()
    fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - t


def median_time(fn, repeats: int, device: torch.device) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after one warm-up (CUDA-synchronised)."""
    fn()
    return statistics.median(_call_time(fn, device) for _ in range(repeats))


def alternating_medians(fns: dict, rounds: int, steps: int, device: torch.device) -> dict[str, float]:
    """For each ``name: fn``, the median over ``rounds`` of the per-round median wall time of ``steps`` calls,
    the cells alternating round by round (so that a shared machine's load falls on all of them alike);
    one warm-up call each first."""
    for fn in fns.values():
        fn()
    per_round = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            per_round[name].append(statistics.median(_call_time(fn, device) for _ in range(steps)))
    return {name: statistics.median(v) for name, v in per_round.items()}


@torch.inference_mode()
def bmm_peak_gflops(device: torch.device, rows=(64, 512, 4096), members: int = 7, width: int = 200,
                    repeats: int = 20, dtype: torch.dtype = torch.float32) -> dict[int, float]:
    """GFLOP/s of ``torch.bmm([E, B, w] x [E, w, w])``, the ensemble's hidden-layer shape, in ``dtype``."""
    out = {}
    for b in rows:
        x = torch.randn(members, b, width, device=device, dtype=dtype)
        w = torch.randn(members, width, width, device=device, dtype=dtype)
        dt = median_time(lambda: torch.bmm(x, w), repeats, device)
        out[b] = 2 * members * b * width * width / dt / 1e9
    return out


def machine_info(device: torch.device) -> dict:
    name = platform.processor() or platform.machine()
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                name = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    if device.type == "cuda":
        name = torch.cuda.get_device_name(device)
    else:  # the project's name for the CPU: with torch's kernel level and MKL's code path, which change timings
        from torchrl_bies.runtime import machine_name
        name = machine_name()
    return {"machine": name, "cpus": os.cpu_count(), "threads": torch.get_num_threads(), "device": str(device),
            "torch": torch.__version__}


def print_header(result: dict, peak: dict[int, float]) -> None:
    """The machine line and the bmm peak, as every benchmark prints them first."""
    print(f"machine: {result['machine']}, {result['cpus']} CPUs, torch threads {result['threads']}, "
          f"{result['device']}")
    print("bmm peak [7,B,200]x[7,200,200]: " + ", ".join(f"B={k}: {v:.1f} GFLOP/s" for k, v in peak.items()))


def write_result(result: dict, out: str) -> None:
    """Writes a benchmark's JSON (``benchmarks/report.py`` renders it)."""
    import json
    from pathlib import Path

    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(result, indent=1))
