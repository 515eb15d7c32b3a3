"""MKL's Intel code path on an AMD CPU against its generic one (``torchrl_bies.mkl_dispatch``), issue #45.

    python benchmarks/mkl_dispatch.py                 # JSON to benchmarks/results/mkl_dispatch.json
    python benchmarks/mkl_dispatch.py --threads 2 --rounds 7

MKL picks its kernels when torch loads, so each cell is its own process, started with
``TORCHRL_BIES_MKL_DISPATCH=auto`` (the Intel path on an AMD CPU) or ``off`` (MKL's own choice), the two
alternating round by round so that a shared machine's load falls on both alike. Each process times, on a
fresh hopper-sized 7 × 4×200 ensemble: one ensemble layer's batched matmul (``[7, 256, 201] × [7, 201,
200]``), the S-MDP training step at batch 256 (``step=fused`` with fused Adam, the default, and
``step=autograd``), as ``benchmarks/train_levers.py`` builds them; per cell the median over rounds of the
per-round median [ms]. On an Intel CPU, or where the library cannot be built, both cells run the same path
and the ratio is 1 (the JSON records each cell's ``machine``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).parent
REPO = HERE.parent

#: one process's measurements (JSON on stdout); argv: threads, steps
CELL = r'''
import json, sys, time
import torchrl_bies  # first: MKL's dispatch is decided before torch loads
import torch
sys.path.insert(0, BENCH)
from train_levers import _cell
from torchrl_bies.runtime import flush_denormals, machine_name
threads, steps = int(sys.argv[1]), int(sys.argv[2])
torch.set_num_threads(threads)
flush_denormals()
def median_ms(fn):
    for _ in range(5):
        fn()
    times = []
    for _ in range(steps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    times.sort()
    return 1e3 * times[len(times) // 2]
a, b = torch.randn(7, 256, 201), torch.randn(7, 201, 200)
x, y = torch.randn(20_000, 14), torch.randn(20_000, 12)
out = {"bmm": median_ms(lambda: torch.bmm(a, b)),
       "fused step": median_ms(_cell(256, True, False, x, y, step_kind="fused")[1]),
       "autograd step": median_ms(_cell(256, False, False, x, y)[1]),
       "machine": machine_name(), "active": torchrl_bies.mkl_dispatch.STATE["active"]}
print("RESULT " + json.dumps(out))
'''.replace("BENCH", repr(str(HERE)))

WORKLOADS = ("bmm", "fused step", "autograd step")


def _run(dispatch: str, threads: int, steps: int) -> dict:
    env = {**os.environ, "TORCHRL_BIES_MKL_DISPATCH": dispatch, "OMP_NUM_THREADS": str(threads),
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", CELL, str(threads), str(steps)], capture_output=True, text=True,
                          env=env, timeout=900)
    if done.returncode != 0:
        raise SystemExit(f"mkl_dispatch: the {dispatch} cell failed: {done.stderr.strip()[-600:]}")
    return json.loads(next(line for line in done.stdout.splitlines() if line.startswith("RESULT "))[7:])


def summarise(rounds: list[dict[str, dict]]) -> dict:
    """Per workload and dispatch the median over rounds, and the ratio ``auto / off``.

    >>> r = [{"auto": {"bmm": 2.0}, "off": {"bmm": 4.0}}, {"auto": {"bmm": 1.0}, "off": {"bmm": 3.0}},
    ...      {"auto": {"bmm": 2.0}, "off": {"bmm": 5.0}}]
    >>> summarise(r)["bmm"]
    {'auto_ms': 2.0, 'off_ms': 4.0, 'ratio': 0.5}
    """
    out = {}
    for name in rounds[0]["auto"]:
        if name in WORKLOADS:
            on = statistics.median(r["auto"][name] for r in rounds)
            off = statistics.median(r["off"][name] for r in rounds)
            out[name] = {"auto_ms": on, "off_ms": off, "ratio": on / off}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=30, help="timed repetitions per workload and cell")
    parser.add_argument("--out", default=str(HERE / "results" / "mkl_dispatch.json"))
    args = parser.parse_args()
    if min(args.threads, args.rounds, args.steps) < 1:
        parser.error("--threads, --rounds and --steps must be positive integers")
    load, rounds = [os.getloadavg()[0]], []
    for k in range(args.rounds):
        order = ("auto", "off") if k % 2 == 0 else ("off", "auto")
        rounds.append({d: _run(d, args.threads, args.steps) for d in order})
        print(f"round {k + 1}: " + ", ".join(f"{d} {name} {rounds[-1][d][name]:.2f} ms" for d in ("auto", "off")
                                             for name in WORKLOADS), flush=True)
    load.append(os.getloadavg()[0])
    result = {"machines": {d: rounds[0][d]["machine"] for d in ("auto", "off")},
              "active": {d: rounds[0][d]["active"] for d in ("auto", "off")}, "cpus": os.cpu_count(),
              "threads": args.threads, "rounds": args.rounds, "steps": args.steps, "loadavg_1min": load,
              "date": time.strftime("%Y-%m-%d %H:%M"), "workloads": summarise(rounds)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    for name, w in result["workloads"].items():
        print(f"{name}: Intel path {w['auto_ms']:.2f} ms, MKL's own {w['off_ms']:.2f} ms ({w['ratio']:.2f}×)")


if __name__ == "__main__":
    main()
