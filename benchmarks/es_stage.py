"""The ES stage of the README's main job: this checkout against another commit, at 1 and 2 threads.

    python benchmarks/es_stage.py --baseline 34e124d                  # 5 iterations per cell, 3 rounds
    python benchmarks/es_stage.py --baseline 34e124d --iterations 10 --rounds 2 -- algo=bies_con_sgd

Each cell is one process that builds the main job's ES stage with the project's own factories (the
dataset, the shipped S-MDP, the searcher, the problem, the real-env evaluator, :class:`ESLoop`) and runs
``--iterations`` iterations from one θ₀, the main job's behaviour clone (fitted once, by this checkout,
and given to every cell), in a fresh run directory; the baseline cells run from a temporary ``git
worktree`` of ``--baseline``. Cells alternate within each round, so machine load hits them alike. Per
cell: the median seconds per ES iteration (``metrics.csv``'s ``wall_time_s``: the S-MDP rollouts, the
update, θ's model score, and the real-env evaluation where one falls; ``algo.eval.every`` sets how often),
and the ratio to the baseline at the same threads. It also says whether each checkout's ``metrics.csv``
is the same at every thread count (every column but the wall time).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(Path(__file__).parent))

from common import write_result  # noqa: E402

#: the main job's ES stage built in a checkout: argv = theta0 path, run dir (or output), threads, iterations,
#: overrides (JSON); defines ``cfg, data, policy, searcher, problem, evaluate`` (``benchmarks/es_profile.py`` too)
BUILD = r'''
import inspect, json, sys
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch
from torchrl_bies.builders import make_evaluator, make_experiment_env, make_policy
from torchrl_bies.config import experiment_config
from torchrl_bies.data import make_offline_data
from torchrl_bies.es.from_config import make_problem, make_searcher
from torchrl_bies.refusals import start_run
from torchrl_bies.trainers.loop import ESLoop

theta0, run_dir, threads, iterations, overrides = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), \
    json.loads(sys.argv[5])
cfg = experiment_config("hopper", "medium", overrides=[f"threads={threads}", "progress=false", *overrides])
threads, seeds = start_run(cfg)
data = make_offline_data(cfg.env.name, cfg.data, progress=False)
env, _ = make_experiment_env(cfg, data, "cpu", progress=False)
policy = make_policy(cfg.algo.policy, data)
policy.load_state_dict(torch.load(theta0, weights_only=True))
searcher = make_searcher(cfg.algo, policy.flat_parameters(), seeds.searcher)
try:  # the run's own choice of workers (parallel=blocks|intra_op), where the checkout has one
    from torchrl_bies.es.from_config import rollout_workers
    kwargs = {"workers": rollout_workers(cfg.parallel, threads)}
except ImportError:
    kwargs = {"workers": threads} if "workers" in inspect.signature(make_problem).parameters else {}
problem = make_problem(cfg.algo, env, policy, seed=cfg.seed, **kwargs)
evaluate = make_evaluator(cfg.algo.eval, cfg.env.name, seeds.eval, data.stats.ref_scores, progress=False)
'''

#: what a cell runs, in its checkout (the arguments of :data:`BUILD`)
CELL = BUILD + r'''
ESLoop(searcher, problem, policy, evaluate, run_dir, score=data.stats.normalized_score,
       eval_every=cfg.algo.eval.every, progress=False).run(iterations)
'''

#: the behaviour clone every cell starts from, fitted once by this checkout
CLONE = r'''
import sys
import torchrl_bies  # noqa: F401  (first: MKL's dispatch is decided before torch loads)
import torch
from torchrl_bies.builders import make_initial_policy
from torchrl_bies.config import experiment_config
from torchrl_bies.data import make_offline_data
from torchrl_bies.refusals import start_run

cfg = experiment_config("hopper", "medium", overrides=["progress=false"])
_, seeds = start_run(cfg)
data = make_offline_data(cfg.env.name, cfg.data, progress=False)
policy, _ = make_initial_policy(cfg.algo, data, seeds, "cpu", progress=False)
torch.save(policy.state_dict(), sys.argv[1])
'''


def _python(checkout: Path, threads: int, code: str, *argv: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": str(threads)}
    subprocess.run([sys.executable, "-c", code, *argv], check=True, env=env, cwd=checkout)


def _rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def _per_iteration(rows: list[dict]) -> list[float]:
    wall = [float(r["wall_time_s"]) for r in rows]
    return [b - a for a, b in zip([0.0, *wall], wall)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", required=True, help="the commit to compare with (e.g. the code before a change)")
    parser.add_argument("--iterations", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "es_stage.json"))
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of every cell (e.g. algo=bies_con_sgd)")
    args = parser.parse_args()
    from torchrl_bies.runtime import machine_name

    scratch = Path(tempfile.mkdtemp(prefix="bies_es_stage_"))
    base = scratch / "baseline"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(base), args.baseline], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    theta0 = scratch / "theta0.pt"
    cells = [(name, t) for t in args.threads for name in ("baseline", "this")]
    times: dict = {c: [] for c in cells}
    metrics: dict = {}
    load = [os.getloadavg()[0]]
    try:
        _python(REPO, max(args.threads), CLONE, str(theta0))
        for r in range(args.rounds):
            for name, t in cells:
                run_dir = scratch / f"{name}-t{t}-r{r}"
                _python(base if name == "baseline" else REPO, t, CELL, str(theta0), str(run_dir), str(t),
                        str(args.iterations), json.dumps(args.overrides))
                rows = _rows(run_dir)
                times[(name, t)] += _per_iteration(rows)
                metrics[(name, t)] = [{k: v for k, v in row.items() if k != "wall_time_s"} for row in rows]
                print(f"round {r + 1}/{args.rounds} {name} threads={t}: "
                      f"{statistics.median(_per_iteration(rows)):.2f} s/iteration", flush=True)
        load.append(os.getloadavg()[0])
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)], check=False)
        shutil.rmtree(scratch, ignore_errors=True)
    median = {c: statistics.median(v) for c, v in times.items()}
    lo, hi = min(args.threads), max(args.threads)
    parallel = next((o.split("=", 1)[1] for o in args.overrides if o.lstrip("+").startswith("parallel=")), None)
    if parallel is None:  # this checkout's default
        from torchrl_bies.config import experiment_config
        parallel = experiment_config("hopper", "medium").get("parallel", "blocks")
    result = {"machine": machine_name(), "cpus": os.cpu_count(), "baseline": args.baseline, "parallel": parallel,
              "iterations": args.iterations, "rounds": args.rounds, "overrides": args.overrides,
              "loadavg_1min": load, "date": time.strftime("%Y-%m-%d %H:%M"),
              "s_per_iteration": {f"{n}@{t}": median[(n, t)] for n, t in cells},
              "ratio_to_baseline": {f"this@{t}": median[("this", t)] / median[("baseline", t)] for t in args.threads},
              f"this@{hi}_over_baseline@{lo}": median[("this", hi)] / median[("baseline", lo)],
              "same_metrics_at_every_thread_count": {
                  name: len({json.dumps(metrics[(name, t)]) for t in args.threads}) == 1 for name in ("baseline", "this")}}
    for key, value in result.items():
        print(f"{key}: {value}")
    write_result(result, args.out)


if __name__ == "__main__":
    main()
