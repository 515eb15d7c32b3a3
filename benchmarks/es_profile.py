"""Where one ES iteration's time goes: the main job's population rollout under torch's profiler (issue #45).

    python benchmarks/es_profile.py                  # JSON to benchmarks/results/es_profile.json
    python benchmarks/es_profile.py --threads 1 -- algo=es_wp_adam_crn

One process builds the README main job's ES stage exactly as ``benchmarks/es_stage.py`` does (its ``BUILD``:
the dataset, the shipped S-MDP, the searcher and the problem, θ₀ the main job's behaviour clone), evaluates one
population to warm up, then times one more (``evaluate(ask())``: 2N candidates × M starts × H steps through the
ensemble) without the profiler and one with it. Reported: each op's share of the profiled self CPU time, grouped
into the batched matmuls (``bmm``, ``baddbmm``, ``mm``, ``addmm``: the ensemble's and the policy's layers) and the
rest, and the bound the matmul share sets on the ES stage at ``k`` threads: with everything but the matmuls free
and the matmuls sped up k× (perfect scaling), an iteration would still take ``share × t₁ / k``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))

from common import write_result  # noqa: E402
from es_stage import BUILD, CLONE, _python  # noqa: E402

#: the ops counted as matmuls
MATMULS = ("aten::bmm", "aten::baddbmm", "aten::mm", "aten::addmm")

PROFILE = BUILD + r'''
import time
from torch.profiler import ProfilerActivity, profile
problem.evaluate(searcher.ask())  # warm-up
t = time.perf_counter()
problem.evaluate(searcher.ask())
plain = time.perf_counter() - t
with profile(activities=[ProfilerActivity.CPU]) as prof:
    problem.evaluate(searcher.ask())
ops = {e.key: {"self_s": e.self_cpu_time_total / 1e6, "calls": e.count} for e in prof.key_averages()}
with open(run_dir, "w") as f:
    json.dump({"evaluate_s": plain, "ops": ops, "threads": threads}, f)
'''


def summarise(ops: dict[str, dict], top: int = 12) -> dict:
    """The matmul share of the self CPU time and the ``top`` ops by self time (with their shares).

    >>> s = summarise({"aten::bmm": {"self_s": 3.0, "calls": 5}, "aten::silu_": {"self_s": 1.0, "calls": 4}})
    >>> s["matmul_share"], s["top"][1]["op"], s["top"][1]["share"]
    (0.75, 'aten::silu_', 0.25)
    """
    total = sum(v["self_s"] for v in ops.values())
    matmul = sum(v["self_s"] for k, v in ops.items() if k in MATMULS)
    ranked = sorted(ops.items(), key=lambda kv: -kv[1]["self_s"])[:top]
    return {"total_self_s": total, "matmul_share": matmul / total if total else None,
            "top": [{"op": k, "self_s": v["self_s"], "calls": v["calls"], "share": v["self_s"] / total}
                    for k, v in ranked]}


def print_top(top: list[dict]) -> None:
    """The ``top`` rows of :func:`summarise`, one op per line."""
    for row in top:
        print(f"  {row['op']:<32} {100 * row['share']:5.1f} %  {row['calls']:>7} calls")


def main() -> None:
    argv = sys.argv[1:]
    overrides = argv[argv.index("--") + 1:] if "--" in argv else []
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "es_profile.json"))
    args = parser.parse_args(argv[:argv.index("--")] if "--" in argv else argv)
    from torchrl_bies.runtime import machine_name

    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory(prefix="bies_es_profile_") as scratch:
        theta0, raw = Path(scratch) / "theta0.pt", Path(scratch) / "profile.json"
        _python(REPO, args.threads, CLONE, str(theta0))
        _python(REPO, args.threads, PROFILE, str(theta0), str(raw), str(args.threads), "0", json.dumps(overrides))
        measured = json.loads(raw.read_text())
    load.append(os.getloadavg()[0])
    summary = summarise(measured["ops"])
    result = {"machine": machine_name(), "cpus": os.cpu_count(), "threads": args.threads, "overrides": overrides,
              "loadavg_1min": load, "date": time.strftime("%Y-%m-%d %H:%M"),
              "evaluate_s": measured["evaluate_s"], **summary}
    if summary["matmul_share"] is None:
        raise SystemExit("error: the profiler recorded no op (no self time): nothing to report")
    print(f"one population evaluation: {measured['evaluate_s']:.2f} s at {args.threads} thread(s); "
          f"matmuls {100 * summary['matmul_share']:.1f} % of the profiled self time")
    print_top(summary["top"])
    write_result(result, args.out)


if __name__ == "__main__":
    main()
