"""Does a passive OpenMP wait policy cost anything? One ensemble training step, threads x OMP_WAIT_POLICY.

    python benchmarks/wait_policy.py              # JSON to benchmarks/results/wait_policy.json
    python benchmarks/wait_policy.py --load 1     # the same beside one busy single-thread process

The wait policy is read once, when OpenMP starts, so each (threads, policy) cell is its own subprocess
timing ``--repeats`` batch-256 steps of the default 7 x 4x200 ensemble (``train.py``'s ``train_step``);
the cells run in alternation for ``--rounds`` rounds and each cell reports the median over rounds of its
per-round median. ``--load N`` starts N busy single-thread processes (a plain matmul loop) beside the
timings: the oversubscription case of issue #13 (two 2-thread jobs on 2 cores), where a spinning
OpenMP wait is the suspected cost.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import machine_info, write_result  # noqa: E402

CELL = r"""
import json, sys
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch
sys.path.insert(0, {bench!r})
from common import median_time
from train import train_step
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.runtime import flush_denormals
torch.set_num_threads({threads}); flush_denormals(); torch.manual_seed(0)
model = GaussianEnsemble(11, 3); opt = torch.optim.Adam(model.parameters(), lr=1e-3)
x, y = torch.randn(20000, 14), torch.randn(20000, 12)
idx = torch.randint(20000, (model.num_members, 256))
print(json.dumps(median_time(lambda: train_step(model, opt, x[idx], y[idx]), {repeats}, torch.device("cpu"))))
"""

LOAD = "import torchrl_bies\nimport torch\ntorch.set_num_threads(1)\na = torch.randn(400, 400)\nwhile True:\n    a = (a @ a).tanh()\n"


def cell(threads: int, policy: str | None, repeats: int) -> float:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS")}
    if policy is not None:
        env["OMP_WAIT_POLICY"] = policy
    code = CELL.format(bench=str(Path(__file__).parent), threads=threads, repeats=repeats)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--load", type=int, default=0, help="busy single-thread processes beside the timings")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    import torch

    cells = [(t, p) for t in args.threads for p in (None, "PASSIVE")]
    load = [subprocess.Popen([sys.executable, "-c", LOAD]) for _ in range(args.load)]
    try:
        times = {c: [] for c in cells}
        for _ in range(args.rounds):  # alternating: drifts of a shared machine hit every cell alike
            for c in cells:
                times[c].append(cell(c[0], c[1], args.repeats))
    finally:
        for p in load:
            p.kill()
    result = machine_info(torch.device("cpu"))
    result.update(load=args.load, rounds=args.rounds, repeats=args.repeats, loadavg=os.getloadavg()[0],
                  cells=[{"threads": t, "policy": p or "default", "ms": 1e3 * statistics.median(times[(t, p)])}
                         for t, p in cells])
    for c in result["cells"]:
        print(f"threads {c['threads']}, OMP_WAIT_POLICY {c['policy']:>8}: {c['ms']:.1f} ms/step")
    name = "wait_policy" if not args.load else f"wait_policy_load{args.load}"
    write_result(result, args.out or str(Path(__file__).parent / "results" / f"{name}.json"))
    print(json.dumps(result["cells"]))


if __name__ == "__main__":
    main()
