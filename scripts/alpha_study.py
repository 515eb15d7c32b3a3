"""The adaptive-α study of issue #8 (protocol and selection rule: docs/results_preamble.md, "Study: an adaptive α").

    python scripts/alpha_study.py --task hopper --seeds 0                      # screening, every variant
    python scripts/alpha_study.py --task walker2d --seeds 1 2 --variants ars_alive_sgd ars_alive_adam
    python scripts/alpha_study.py --select                     # apply the declared selection rule to the archive
    python scripts/alpha_study.py --acceptance                 # the default over seeds 0-2 (issue #8's acceptance)
    python scripts/alpha_study.py --task hopper --label hopper-linear --baselines bc es_wp \\
        --extra data.source=minari data.dataset_id=torchrl_bies/hopper/linear-noise10pct-n200000-v1 \\
        model.train.holdout_unit=rows model.train.max_epochs=40 --archive docs/results_runs_linear

Runs ``examples/bies.py`` once per (variant, seed) in turn, one torch thread each
(``OMP_NUM_THREADS=1``), skips runs whose ``summary.json`` exists (a killed study
resumes: the unfinished run continues from its checkpoint), and archives every finished
run (``summary.json``, ``metrics.csv``; its plots are not archived) under
``--archive/<label, default <task>-medium>/<bies_<variant> or the baseline's config name>/seed<k>``.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

#: the screened grid: {ars, l2} × {horizon, alive} × {adam, sgd}; everything else is torchrl_bies/conf/algo/bies_paper.yaml.
#: SGD step sizes give an initial per-coordinate RMS step ≈ 0.0035 (docs/results_preamble.md).
VARIANTS = {
    "ars_alive_sgd": {"grad_normalization": "ars", "q_average": "alive", "optimizer": "sgd", "lr": 0.01},
    "ars_alive_adam": {"grad_normalization": "ars", "q_average": "alive", "optimizer": "adam", "lr": 0.005},
    "ars_horizon_sgd": {"grad_normalization": "ars", "q_average": "horizon", "optimizer": "sgd", "lr": 0.01},
    "ars_horizon_adam": {"grad_normalization": "ars", "q_average": "horizon", "optimizer": "adam", "lr": 0.005},
    "l2_alive_sgd": {"grad_normalization": "l2", "q_average": "alive", "optimizer": "sgd", "lr": 0.35},
    "l2_horizon_sgd": {"grad_normalization": "l2", "q_average": "horizon", "optimizer": "sgd", "lr": 0.35},
    "l2_horizon_adam": {"grad_normalization": "l2", "q_average": "horizon", "optimizer": "adam", "lr": 0.005},
    # l2_alive_adam is algo=bies_l2_alive (archived in docs/results_runs), and none_horizon_adam is bies_paper
}
#: tasks whose env never terminates: there a ``horizon`` variant is its ``alive`` twin (every rollout lives H steps,
#: so Σq/H = Σq/L bit for bit: tests/es/test_problem.py), so only the twin runs and the selection reads it for both
NO_TERMINATION = ("halfcheetah-medium",)


def alive_twin(variant: str) -> str:
    return variant.replace("_horizon_", "_alive_")


def run_name(variant: str) -> str:
    """A variant's ``algo.name`` (``bies_<variant>``), or a baseline's config name as it is."""
    return f"bies_{variant}" if variant in VARIANTS else variant


def run_dir(label: str, variant: str, seed: int) -> Path:
    return Path("outputs") / "alpha_study" / label / run_name(variant) / f"seed{seed}"


def command(task: str, variant: str, seed: int, label: str, extra: list[str]) -> list[str]:
    if variant in VARIANTS:
        algo = ["algo=bies_paper", f"algo.name={run_name(variant)}", *(f"algo.{k}={v}" for k, v in VARIANTS[variant].items())]
    else:
        algo = [f"algo={variant}"]
    return [sys.executable, "examples/bies.py", f"env={task}", "data=medium", *algo, f"seed={seed}", "progress=false",
            *extra, f"hydra.run.dir={run_dir(label, variant, seed)}"]


TASKS = ("hopper-medium", "walker2d-medium", "halfcheetah-medium")
#: already-archived runs that are grid points of the study
ARCHIVED_POINTS = {"l2_alive_adam": "bies_l2_alive", "none_horizon_adam": "bies_paper"}


def select(archive: Path, seed: int = 0) -> str:
    """The selection rule of docs/results_preamble.md on the screening seed, as a report; says so when the
    screening is partial (a task without runs, or a variant missing on a task) and declares no winner then."""
    import json

    from torchrl_bies.evaluation.results import ADAPTIVE_IQR, alpha_statistics, collect_runs

    names = {run_name(v): v for v in VARIANTS} | {a: v for v, a in ARCHIVED_POINTS.items()}
    runs = [r for r in collect_runs([archive]) if r["seed"] == seed and r["algo"] in (*names, "bc")]
    bc = {f"{r['env']}-{r['level']}": float(r["initial_score"]) for r in runs if r["algo"] == "bc"}
    table = {}
    for r in runs:
        if r["algo"] == "bc":
            continue
        task = f"{r['env']}-{r['level']}"
        st = alpha_statistics(r["metrics"]) or {"iqr": 0.0}
        table.setdefault(names[r["algo"]], {})[task] = (float(r["final_score"]), st["iqr"],
                                                        float(r["initial_score"]))
    twins = []
    for task in NO_TERMINATION:
        for v in [*VARIANTS, *ARCHIVED_POINTS]:
            twin = table.get(alive_twin(v), {}).get(task)
            if "_horizon_" in v and task not in table.get(v, {}) and twin is not None:
                table.setdefault(v, {})[task] = twin
                twins.append(f"{v} on {task} = {alive_twin(v)} (no termination: the same objective)")
    lines = [f"seed {seed}: variant | " + " | ".join(TASKS) + " | adaptive tasks | above BC on all | mean final"]
    complete, candidates = True, []
    for v in [*VARIANTS, *ARCHIVED_POINTS]:
        cells = table.get(v, {})
        missing = [t for t in TASKS if t not in cells]
        complete &= not missing
        adaptive = sum(cells[t][1] >= ADAPTIVE_IQR for t in cells)
        above = all(cells[t][0] > cells[t][2] for t in cells) and not missing
        mean = sum(cells[t][0] for t in cells) / max(len(cells), 1)
        lines.append(f"{v} | " + " | ".join(f"{cells[t][0]:.1f} (IQR {cells[t][1]:.3f})" if t in cells else "–"
                                             for t in TASKS)
                     + f" | {adaptive} | {'yes' if above else 'no'} | {mean:.1f}")
        if not missing and adaptive >= 2 and above:
            candidates.append((mean, v.endswith("_sgd"), v.startswith("ars"), v))
    if not complete:
        lines.append("partial screening (a task or a variant has no run yet): no winner declared")
    elif not candidates:
        lines.append("no adaptive variant ends above BC on every task (rule step 4)")
    else:
        ranked = sorted(candidates, reverse=True)
        lines.append("best two adaptive variants (to run on seeds 1-2): " + ", ".join(c[3] for c in ranked[:2]))
        if len(ranked) == 1:  # step 3 compares two; with one, it is the winner and seeds 1-2 report it
            lines.append(f"the only adaptive variant above BC on every task: {ranked[0][3]} is the winner "
                         f"(algo=bies); seeds 1-2 are its held-out report")
    lines += twins
    lines.append(f"BC starts: {json.dumps(bc)}")
    return "\n".join(lines)


def acceptance(archive: Path, seeds=(0, 1, 2)) -> str:
    """Issue #8's acceptance on the archive, as a report: per medium task, the default's (``bies``, with the
    study's ``bies_ars_alive_sgd`` runs of the same configuration) final score and BC start per seed, its α
    range and IQR, ES w/p; the 3-seed means, the mean over the held-out seeds 1-2, and the two verdicts (above
    its BC start on every task; above ES w/p in the mean over the tasks). Says which seeds are missing."""
    from torchrl_bies.evaluation.paper import seed_runs
    from torchrl_bies.evaluation.results import alpha_statistics, collect_runs, mean_std

    runs = collect_runs([archive])
    lines = ["task | seed: bies final (BC start; α range, IQR) | bies mean | BC mean | ES w/p mean (bies's seeds) | "
             "held-out bies mean (seeds 1-2)"]
    above_bc, bies_means, es_means, missing = [], [], [], []
    for task in TASKS:
        env, level = task.split("-", 1)
        bies = {k: r for k, r in seed_runs(runs, env, level, "bies").items() if k in seeds}
        es = {k: r for k, r in seed_runs(runs, env, level, "es_wp").items() if k in seeds}
        missing += [f"{task} bies seed {k}" for k in seeds if k not in bies]
        missing += [f"{task} es_wp seed {k}" for k in seeds if k not in es]
        cells = []
        for k, r in sorted(bies.items()):
            st = alpha_statistics(r["metrics"]) or {"min": float("nan"), "max": float("nan"), "iqr": float("nan")}
            cells.append(f"{k}: {float(r['final_score']):.1f} ({float(r['initial_score']):.1f}; "
                         f"[{st['min']:.2f}, {st['max']:.2f}], {st['iqr']:.3f})")
        if not bies:
            lines.append(f"{task} | – | – | – | – | –")
            continue
        final = mean_std([float(r["final_score"]) for r in bies.values()])[0]
        start = mean_std([float(r["initial_score"]) for r in bies.values()])[0]
        same = [float(r["final_score"]) for k, r in es.items() if k in bies]  # ES w/p on the seeds bies has
        es_mean = mean_std(same)[0] if same else float("nan")
        held = [float(r["final_score"]) for k, r in bies.items() if k != 0]
        above_bc.append(final > start)
        bies_means.append(final)
        es_means.append(es_mean)
        lines.append(f"{task} | " + "; ".join(cells) + f" | {final:.1f} ({len(bies)}) | {start:.1f} | "
                     f"{es_mean:.1f} ({len(same)}) | " + (f"{mean_std(held)[0]:.1f} ({len(held)})" if held else "–"))
    if bies_means:
        lines.append(f"above its BC start (mean over seeds) on {sum(above_bc)} of {len(above_bc)} task(s)")
        lines.append(f"mean over the tasks: bies {sum(bies_means) / len(bies_means):.1f}, "
                     f"ES w/p {sum(es_means) / len(es_means):.1f}")
    lines.append("complete: every task has seeds " + ", ".join(map(str, seeds)) if not missing
                 else "partial: missing " + ", ".join(missing))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=["hopper", "walker2d", "halfcheetah"])
    parser.add_argument("--select", action="store_true", help="apply the selection rule to --archive and stop")
    parser.add_argument("--acceptance", action="store_true",
                        help="report issue #8's acceptance (the default over seeds 0-2) from --archive and stop")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument("--baselines", nargs="*", default=[], help="config names run as they are (bc, es_wp, ...)")
    parser.add_argument("--extra", nargs="*", default=[], help="overrides for every run (e.g. another dataset)")
    parser.add_argument("--label", default=None, help="task label of the run and archive folders (<task>-medium)")
    parser.add_argument("--archive", type=Path, default=Path("docs/results_runs"))
    args = parser.parse_args()
    if args.select:
        print(select(args.archive))
        return
    if args.acceptance:
        print(acceptance(args.archive))
        return
    if args.task is None:
        parser.error("--task is required (or --select)")
    from torchrl_bies.evaluation.results import archive_run

    label = args.label or f"{args.task}-medium"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    for seed in args.seeds:
        for variant in [*args.baselines, *args.variants]:
            if f"{args.task}-medium" in NO_TERMINATION and "_horizon_" in variant:
                print(f"[alpha_study] {label} {variant}: not run, it is {alive_twin(variant)} (no termination)")
                continue
            out = run_dir(label, variant, seed)
            dst = args.archive / label / run_name(variant) / f"seed{seed}"
            if not (out / "summary.json").is_file():
                print(f"[alpha_study] {label} {variant} seed {seed}", flush=True)
                subprocess.run(command(args.task, variant, seed, label, args.extra), env=env, check=True)
            if not (dst / "summary.json").is_file():
                archive_run(out, dst)


if __name__ == "__main__":
    main()
