"""One resumable sweep of tasks × methods × seeds: the paper's Tables 2, 3 and 4 (issue #9).

    python examples/sweep.py --preset table2 --jobs 2                       # 12 tasks × 4 methods × 3 seeds
    python examples/sweep.py --tasks hopper-medium walker2d-mixed --methods bc bies es_wp --seeds 0 1
    python examples/results.py sweeps/table2/runs --out docs/results      # the tables, once runs exist

Stage 1 trains one S-MDP per (task, seed) with ``examples/train_smdp.py`` (its model-quality
report goes to ``<dir>/smdp/<task>/seed<k>/smdp_report.json``); stage 2 runs every method on it
with ``examples/bies.py`` (``<dir>/runs/<task>/<method>/seed<k>``). The sweep directory is fixed
(``sweeps/<preset>`` or ``--dir``), so running the same command after a kill skips the finished
jobs (their ``summary.json`` / ``smdp_report.json`` exists) and resumes the unfinished ones from
their checkpoints. ``--jobs`` jobs run side by side, each with ``cpus // jobs`` torch threads, and each logs
a line per S-MDP epoch or per ~5 % of its run to its ``job.log``. With ``--archive DIR`` each finished run's summary, metrics and curve are also copied to
``DIR/<task>/<method>/seed<k>`` (the layout of ``docs/results_runs``) the moment it finishes, so that
they can be committed one by one while the sweep goes on; ``--smdp-reports DIR`` does the same for each
trained S-MDP's model-quality report (``DIR/<task>-seed<k>.json``, the layout of ``docs/smdp``). Anything after ``--`` is passed to
every job (e.g. ``-- model=tiny +experiment=quick``).
"""
from __future__ import annotations

import argparse
import itertools
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from torchrl_bies.tasks import ENVS, LEVELS  # noqa: E402
from torchrl_bies.evaluation.results import PROJECT_METHODS, archive_run  # noqa: E402
from torchrl_bies.runtime import available_cpus  # noqa: E402

ALL_TASKS = [f"{env}-{level}" for level in ("random", "medium", "medium-replay", "medium-expert") for env in
             ("halfcheetah", "hopper", "walker2d")]
PRESETS = {
    # Table 2: 12 tasks; the project's methods (COMO-CMA-ES and MOPO ran on the medium tasks: docs/results.md)
    "table2": (ALL_TASKS, list(PROJECT_METHODS)),
    # Table 3: BiES vs ES w/p on hopper and walker2d, five levels (mixed included)
    "table3": ([f"{env}-{level}" for env in ("hopper", "walker2d")
                for level in ("random", "medium", "medium-replay", "medium-expert", "mixed")], ["bies", "es_wp"]),
    # Table 4: with vs without BC initialisation, 15 tasks
    "table4": ([f"{env}-{level}" for level in ("random", "medium", "medium-replay", "medium-expert", "mixed")
                for env in ("halfcheetah", "hopper", "walker2d")], ["bies", "bies_no_bc"]),
}


def split_task(task: str) -> tuple[str, str]:
    """``"walker2d-medium-replay"`` -> ``("walker2d", "medium-replay")``, or a one-line error."""
    env, _, level = task.partition("-")
    if env not in ENVS or level not in LEVELS:
        raise SystemExit(f"error: unknown task {task!r}: <env>-<level> with env in {', '.join(ENVS)} and level in "
                         f"{', '.join(LEVELS)}")
    return env, level


def run_job(cmd: list[str], done: Path, log: Path, threads: int) -> tuple[Path, int, float]:
    """Runs one job unless its product ``done`` exists; returns ``(done, returncode, seconds)``."""
    if done.is_file():
        return done, 0, 0.0
    log.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    with open(log, "a") as f:
        rc = subprocess.run(cmd, cwd=REPO, env=env, stdout=f, stderr=subprocess.STDOUT).returncode
    return done, rc, time.perf_counter() - t0


def main() -> None:
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None)
    parser.add_argument("--tasks", nargs="+", default=None, help="<env>-<level> (default: the preset's)")
    parser.add_argument("--methods", nargs="+", default=None, help="algo configs (default: the preset's)")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--jobs", type=int, default=2, help="jobs side by side (each gets cpus // jobs threads)")
    parser.add_argument("--dir", type=Path, default=None, help="sweep directory (default: sweeps/<preset>)")
    parser.add_argument("--archive", type=Path, default=None,
                        help="copy each finished run's summary, metrics and curve to ARCHIVE/<task>/<method>/seed<k>")
    parser.add_argument("--smdp-reports", type=Path, default=None,
                        help="copy each trained S-MDP's smdp_report.json to SMDP_REPORTS/<task>-seed<k>.json")
    args = parser.parse_args(argv)
    if args.preset is None and (args.tasks is None or args.methods is None):
        parser.error("give --preset, or both --tasks and --methods")
    tasks = args.tasks or PRESETS[args.preset][0]
    methods = args.methods or PRESETS[args.preset][1]
    if args.jobs < 1:
        parser.error(f"--jobs must be ≥ 1, got {args.jobs}")
    sweep = (args.dir or Path("sweeps") / (args.preset or "custom")).resolve()
    threads = max(1, available_cpus() // args.jobs)
    args.archive = args.archive and args.archive.resolve()
    args.smdp_reports = args.smdp_reports and args.smdp_reports.resolve()
    parsed = [(t, *split_task(t)) for t in tasks]

    def smdp(task, env, level, seed):
        out = sweep / "smdp" / task / f"seed{seed}"
        cmd = [sys.executable, "examples/train_smdp.py", f"env={env}", f"data={level}", f"seed={seed}",
               *extra, f"hydra.run.dir={out}"]
        return cmd, out / "smdp_report.json", out / "job.log"

    def method(task, env, level, algo, seed):
        out = sweep / "runs" / task / algo / f"seed{seed}"
        cmd = [sys.executable, "examples/bies.py", f"env={env}", f"data={level}", f"algo={algo}", f"seed={seed}",
               *extra, f"hydra.run.dir={out}"]
        return cmd, out / "summary.json", out / "job.log"

    stages = [("S-MDP", [smdp(t, e, lv, s) for (t, e, lv), s in itertools.product(parsed, args.seeds)]),
              ("runs", [method(t, e, lv, a, s) for (t, e, lv), a, s in itertools.product(parsed, methods, args.seeds)])]
    failed = []
    for name, jobs in stages:
        todo = sum(not done.is_file() for _, done, _ in jobs)
        print(f"[sweep] {name}: {len(jobs)} jobs, {len(jobs) - todo} already done, {args.jobs} at a time, "
              f"{threads} thread(s) each -> {sweep}", flush=True)
        with ThreadPoolExecutor(args.jobs) as pool:
            for done, rc, seconds in pool.map(lambda j: run_job(j[0], j[1], j[2], threads), jobs):
                if rc:
                    failed.append(done.parent)
                    print(f"[sweep] FAILED ({rc}): {done.parent} (log: {done.parent / 'job.log'})", flush=True)
                    continue
                if seconds:
                    print(f"[sweep] done in {seconds:.0f}s: {done.parent}", flush=True)
                if args.smdp_reports is not None and name == "S-MDP":
                    report = args.smdp_reports / f"{done.parent.parent.name}-{done.parent.name}.json"
                    if not report.is_file():
                        report.parent.mkdir(parents=True, exist_ok=True)
                        shutil.copy2(done, report)
                        print(f"[sweep] S-MDP report: {report}", flush=True)
                if args.archive is not None and name == "runs":
                    run = done.parent.relative_to(sweep / "runs")
                    if not (args.archive / run / "summary.json").is_file():
                        print(f"[sweep] archived: {archive_run(done.parent, args.archive / run)}", flush=True)
        if failed:
            raise SystemExit(f"error: {len(failed)} job(s) failed; rerun the same command to retry them")
    print(f"[sweep] complete: python examples/results.py {sweep / 'runs'} --out docs/results")


if __name__ == "__main__":
    main()
