"""What the real-env evaluations cost the ES stage, read from archived runs (issue #45, item 1).

    python benchmarks/eval_share.py                 # JSON to benchmarks/results/eval_share.json
    python benchmarks/eval_share.py --runs 'docs/recipe_runs/*/*/bies/seed*'

Every ``eval_every`` iterations the ES loop scores θ in the real environment between two iterations, on the
core the population just used. Overlapping that evaluation with the next iterations can save at most its
own time, so this measures it from the archive instead of timing a new run: in each run's ``metrics.csv``
(``wall_time_s`` is the run's elapsed time when an iteration's row is written, after its evaluation), the
median length of an iteration whose row has a real score minus the median of one without is the
evaluation's time; its share of the stage is that time over ``eval_every`` iterations plus it. Runs with
fewer than three evaluated iterations are left out; a resume's gap is one outlier the medians ignore.
"""
from __future__ import annotations

import argparse
import csv
import glob
import json
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))

from common import write_result  # noqa: E402

#: the archived runs read by default: the main job's configuration (``algo=bies``) on its own S-MDPs
RUNS = "docs/recipe_runs/*/*/bies/seed*"


def eval_cost(rows: list[dict]) -> dict | None:
    """``{"eval_s", "iteration_s", "eval_every", "share"}`` of one run's ``metrics.csv`` rows, or ``None``.

    >>> rows = [{"wall_time_s": str(t), "eval_score": s} for t, s in
    ...         [(1, ""), (2, ""), (3, ""), (5, "9"), (6, ""), (7, ""), (9, "9"), (10, ""), (11, ""), (13, "9")]]
    >>> c = eval_cost(rows)
    >>> c["eval_s"], c["iteration_s"], c["eval_every"], round(c["share"], 3)
    (1.0, 1.0, 3, 0.25)
    """
    wall = [float(r["wall_time_s"]) for r in rows]
    scored = [i for i in range(1, len(rows)) if rows[i]["eval_score"]]
    plain = [wall[i] - wall[i - 1] for i in range(1, len(rows)) if not rows[i]["eval_score"]]
    if len(scored) < 3 or not plain:
        return None
    evaluated = statistics.median(wall[i] - wall[i - 1] for i in scored)
    iteration = statistics.median(plain)
    every = statistics.median(b - a for a, b in zip(scored, scored[1:]))
    extra = evaluated - iteration
    return {"eval_s": extra, "iteration_s": iteration, "eval_every": int(every),
            "share": extra / (every * iteration + extra)}


def by_task(folders: list[Path]) -> dict[str, dict]:
    """Per task (a run folder's ``<task>/<method>/seed<k>``), the medians of :func:`eval_cost` over its runs,
    with the machines and thread counts their ``summary.json`` records."""
    costs: dict[str, list[dict]] = {}
    for folder in folders:
        with open(folder / "metrics.csv", newline="") as f:
            cost = eval_cost(list(csv.DictReader(f)))
        if cost is not None:
            summary = folder / "summary.json"
            info = json.loads(summary.read_text()) if summary.is_file() else {}
            cost.update(machine=str(info.get("machine", "?")), threads=info.get("threads"))
            costs.setdefault(folder.parents[1].name, []).append(cost)
    return {task: {"runs": len(cs), **{k: statistics.median(c[k] for c in cs)
                                       for k in ("eval_s", "iteration_s", "share", "eval_every")},
                   "machines": sorted({c["machine"] for c in cs}), "threads": sorted({str(c["threads"]) for c in cs})}
            for task, cs in sorted(costs.items())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", default=RUNS, help=f"a glob of archived run folders under the repo ({RUNS})")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "eval_share.json"))
    args = parser.parse_args()
    folders = sorted(Path(p) for p in glob.glob(str(REPO / args.runs)) if (Path(p) / "metrics.csv").is_file())
    if not folders:
        raise SystemExit(f"eval_share: no run folder with a metrics.csv matches {args.runs!r} under {REPO}")
    tasks = by_task(folders)
    write_result({"runs_glob": args.runs, "tasks": tasks}, args.out)
    for task, t in tasks.items():
        print(f"{task}: {t['runs']} runs, evaluation {t['eval_s']:.2f} s, iteration {t['iteration_s']:.2f} s, "
              f"share {100 * t['share']:.1f} %")


if __name__ == "__main__":
    main()
