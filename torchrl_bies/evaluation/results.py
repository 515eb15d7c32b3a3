"""Results tables and curves from run directories (the paper's Table 2/3/4 layout).

A run is a folder with ``summary.json`` (``env``, ``level``, ``algo``, ``seed``,
``final_score``) and ``metrics.csv`` (``eval_score`` per iteration or epoch),
as written by ``examples/bies.py`` and ``examples/mopo.py``. Rows are
dataset × environment, columns methods, cells mean ± std over seeds of the
final (last-iteration) policy's normalised score.

Example:
    >>> runs = collect_runs(["multirun/2026-12-12_10-00-00"])  # doctest: +SKIP
    >>> print(results_table(runs)[0])  # doctest: +SKIP
"""
from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

from torchrl_bies.checkpoint import atomic_copy

__all__ = ["collect_runs", "results_table", "details_table", "alpha_table", "alpha_statistics", "plot_task_curves",
           "plot_model_accuracy", "model_accuracy", "curve_mean_std", "paper_table", "PAPER_TABLES", "METHOD_ORDER",
           "ADAPTIVE_IQR", "seed_runs", "seed_scores", "claims_table", "claim_verdict", "PAPER_CLAIMS",
           "archive_run", "ARCHIVED_FILES", "PROJECT_METHODS",
           "load_paper_numbers", "PAPER_METHODS", "SAME_AS"]

#: an MGDA weight is called adaptive when its interquartile range over the iterations is at least this
ADAPTIVE_IQR = 0.05

#: column order (methods not listed come after, alphabetically)
METHOD_ORDER = ["bc", "bies", "bies_paper", "es_wp", "bies_no_bc", "bies_paper_no_bc", "bies_fixed_alpha",
                "bies_l2_alive", "como_cma_es", "mopo", "mbpo"]


def collect_runs(dirs) -> list[dict]:
    """Every run (``summary.json``) under the given folders, with its metrics rows attached."""
    runs = []
    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise FileNotFoundError(f"no such run directory: {d}")
        for path in sorted(d.rglob("summary.json")):
            try:
                summary = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(f"corrupt summary file {path}: {err}") from err
            metrics = path.parent / "metrics.csv"
            summary["metrics"] = _rows(metrics) if metrics.is_file() else []
            summary["curve"] = _curve(metrics) if metrics.is_file() else []
            if summary.get("initial_score") is not None:  # θ₀'s evaluation (BC) starts the curve
                summary["curve"].insert(0, (0.0, float(summary["initial_score"])))
            summary["path"] = str(path.parent)
            runs.append(summary)
    if not runs:
        raise ValueError(f"no runs found under {', '.join(map(str, dirs))} (looked for */summary.json)")
    return runs


#: what a run's archive keeps (the tables and curves read nothing else): its summary, metrics and curve
ARCHIVED_FILES = ("summary.json", "metrics.csv", "plots/learning_curves.png")


def archive_run(src: str | Path, dst: str | Path) -> Path:
    """Copies a finished run's :data:`ARCHIVED_FILES` from its run folder ``src`` to ``dst`` (flat).

    A run without iterations (``bc``) has no metrics or curve; a run without ``summary.json`` is not
    finished and is refused, so an archive never holds a half run. Each file is copied atomically and
    ``summary.json`` last, so an archive with a summary holds the whole run even if a copy was killed.

    Example:
        >>> import json, tempfile
        >>> src, dst = Path(tempfile.mkdtemp()), Path(tempfile.mkdtemp()) / "bc" / "seed0"
        >>> _ = (src / "summary.json").write_text(json.dumps({"final_score": 40.0}))
        >>> sorted(p.name for p in archive_run(src, dst).iterdir())
        ['summary.json']
    """
    src, dst = Path(src), Path(dst)
    if not (src / "summary.json").is_file():
        raise FileNotFoundError(f"{src} has no summary.json: the run is not finished, nothing archived")
    dst.mkdir(parents=True, exist_ok=True)
    for name in sorted(ARCHIVED_FILES, key=lambda n: n == "summary.json"):  # the summary last: its copy = all copied
        if (src / name).is_file():
            atomic_copy(src / name, dst / Path(name).name)
    return dst


def _rows(path: Path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def _curve(path: Path) -> list[tuple[float, float]]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    step_key = "iteration" if rows and "iteration" in rows[0] else "epoch"
    return [(float(r[step_key]), float(r["eval_score"])) for r in rows if r.get("eval_score") not in (None, "")]


def _mean_std(values: list[float]) -> tuple[float, float]:
    m = sum(values) / len(values)
    return m, math.sqrt(sum((v - m) ** 2 for v in values) / len(values))


def _methods(runs) -> list[str]:
    present = {r["algo"] for r in runs}
    return [m for m in METHOD_ORDER if m in present] + sorted(present - set(METHOD_ORDER))


def results_table(runs: list[dict]) -> tuple[str, list[list[str]]]:
    """``(markdown, csv_rows)``: dataset × env rows, method columns, final score mean ± std (n seeds)."""
    cells = defaultdict(list)
    for r in runs:
        cells[(r["level"], r["env"], r["algo"])].append(float(r["final_score"]))
    methods = _methods(runs)
    tasks = sorted({(r["level"], r["env"]) for r in runs})
    md = ["| dataset | env | " + " | ".join(methods) + " |", "|---|---|" + "---:|" * len(methods)]
    rows = [["dataset", "env"] + [f"{m}_{s}" for m in methods for s in ("mean", "std", "n")]]
    for level, env in tasks:
        line, row = [], [level, env]
        for m in methods:
            vals = cells.get((level, env, m))
            if vals:
                mean, std = _mean_std(vals)
                line.append(_seeds_cell(vals))
                row += [f"{mean:.3f}", f"{std:.3f}", str(len(vals))]
            else:
                line.append("–")
                row += ["", "", "0"]
        md.append(f"| {level} | {env} | " + " | ".join(line) + " |")
        rows.append(row)
    return "\n".join(md), rows


#: methods whose summaries carry no meaningful MGDA weight (single objective, or not an ES on (J^r, J^q))
WITHOUT_ALPHA = {"bc", "es_wp", "como_cma_es", "mopo", "mbpo"}

#: stage wall times of ``summary.json["times"]`` shown by :func:`details_table` (seconds)
STAGES = ("data_s", "smdp_s", "bc_s", "es_s")


def _finite(values: list) -> list[float]:
    return [float(v) for v in values if v is not None and not math.isnan(float(v))]


def _cell(values: list) -> str:
    vals = _finite(values)
    if not vals:
        return "–"
    mean, std = _mean_std(vals)
    return f"{mean:.1f} ± {std:.1f}" if len(vals) > 1 else f"{mean:.1f}"


def _seeds_cell(values: list) -> str:
    """``mean ± std (n)`` over seeds; one seed has no spread, so ``mean (1)``; ``– (0)`` without runs.

    >>> _seeds_cell([90.0, 92.0]), _seeds_cell([36.3]), _seeds_cell([])
    ('91.0 ± 1.0 (2)', '36.3 (1)', '– (0)')
    """
    return f"{_cell(values)} ({len(_finite(values))})"


def details_table(runs: list[dict]) -> str:
    """Markdown: one row per task × method, mean ± std over seeds of the starting score (BC for the
    BC-initialised methods), final and best scores, model return of the final θ, the MGDA weight α and
    the wall time of each stage (``data``, ``smdp``, ``bc``, ``es``; a MOPO run reports its total)."""
    groups = defaultdict(list)
    for r in runs:
        groups[(r["level"], r["env"], r["algo"])].append(r)
    order = {m: i for i, m in enumerate(_methods(runs))}
    md = ["| dataset | env | method | seeds | start score | final score | best score | model return | α mean | "
          + " | ".join(f"{st[:-2]} [s]" for st in STAGES) + " | total [s] |",
          "|---|---|---|---:|" + "---:|" * (6 + len(STAGES))]
    for (level, env, algo), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], order[kv[0][2]])):
        times = [r.get("times") or {} for r in rs]
        totals = [sum(t.values()) if t else r.get("wall_time_s") for t, r in zip(times, rs)]
        line = [level, env, algo, str(len(rs)), _cell([r.get("initial_score") for r in rs]),
                _cell([r["final_score"] for r in rs]), _cell([r.get("best_score") for r in rs]),
                _cell([r.get("model_return") for r in rs]),
                _cell([r.get("alpha_mean") for r in rs]) if algo not in WITHOUT_ALPHA else "–",
                *(_cell([t.get(st) for t in times]) for st in STAGES), _cell(totals)]
        md.append("| " + " | ".join(line) + " |")
    return "\n".join(md)


def safeguard_table(runs: list[dict]) -> str:
    """Markdown: per task × method × seed with ES iterations, the final score next to the score of the θ the
    model-only rule :func:`~torchrl_bies.deploy.uncertainty_stop` deploys (its iteration, and where θ's model
    disagreement crossed the threshold); then the mean of both per task × method."""
    from torchrl_bies.deploy import SAFEGUARD_FACTOR, uncertainty_stop

    order = {m: i for i, m in enumerate(_methods(runs))}
    md = [f"| dataset | env | method | seed | start score | final score | deployed score | deployed θ of iteration | "
          f"disagreement × {SAFEGUARD_FACTOR:g} at |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    groups = defaultdict(list)
    for r in sorted(runs, key=lambda r: (r["level"], r["env"], order[r["algo"]], r["seed"])):
        dep = uncertainty_stop(r.get("metrics") or [], r.get("initial_score"))
        if dep is None or dep["score"] is None:
            continue
        groups[(r["level"], r["env"], r["algo"])].append((float(r["final_score"]), float(dep["score"])))
        md.append(f"| {r['level']} | {r['env']} | {r['algo']} | {r['seed']} | {float(r['initial_score']):.1f} | "
                  f"{float(r['final_score']):.1f} | {float(dep['score']):.1f} | {dep['iteration']} | "
                  f"{'–' if dep['crossed_at'] is None else dep['crossed_at']} |")
    md += ["", "| dataset | env | method | seeds | final score | deployed score |", "|---|---|---|---:|---:|---:|"]
    for (level, env, algo), pairs in groups.items():
        md.append(f"| {level} | {env} | {algo} | {len(pairs)} | {_cell([a for a, _ in pairs])} | "
                  f"{_cell([b for _, b in pairs])} |")
    return "\n".join(md)


def curve_mean_std(curves: list[list[tuple[float, float]]], grid):
    """Mean and std over seeds of ``(step, score)`` curves on ``grid`` (progress in [0, 1]).

    Each curve is scaled by its last step and interpolated linearly; before a curve's first
    evaluation it is NaN, not its first score held backwards (MOPO has no evaluation at 0),
    so a plot shows no segment that was never measured.

    >>> import numpy as np
    >>> mean, _ = curve_mean_std([[(5, 1.0), (10, 3.0)]], np.array([0.0, 0.5, 0.75, 1.0]))
    >>> mean.tolist()[1:]
    [1.0, 2.0, 3.0]
    >>> bool(np.isnan(mean[0]))
    True
    """
    import numpy as np

    ys = np.stack([np.interp(grid, np.array([c[0] for c in cv]) / max(c[0] for c in cv),
                             [c[1] for c in cv], left=np.nan) for cv in curves])
    return ys.mean(0), ys.std(0)


_LINESTYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "h", "<", ">")


def method_style(i: int) -> dict:
    """Matplotlib line keywords of the ``i``-th method: a colour, a line style and a marker that together are
    unique per method (up to 44), markers staggered along the line, so that curves lying on top of each
    other (two runs both at 0) stay distinguishable.

    >>> len({tuple(sorted(method_style(i).items())) for i in range(44)})
    44
    """
    import matplotlib.pyplot as plt

    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    return {"color": colors[i % len(colors)], "linestyle": _LINESTYLES[i % len(_LINESTYLES)],
            "marker": _MARKERS[i % len(_MARKERS)], "markevery": (i % 5, 5), "markersize": 4}


def plot_task_curves(runs: list[dict], out_dir: str | Path) -> list[Path]:
    """One PNG per task: evaluation score against training progress (0–1), one line per method
    (mean over seeds, shaded ± std)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for level, env in sorted({(r["level"], r["env"]) for r in runs}):
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for i, m in enumerate(_methods(runs)):
            curves = [r["curve"] for r in runs if (r["level"], r["env"], r["algo"]) == (level, env, m) and r["curve"]]
            if not curves:
                continue
            grid = np.linspace(0, 1, 50)
            if all(max(c[0] for c in cv) == 0 for cv in curves):  # no iterations (bc): a reference level
                level_ = np.array([cv[-1][1] for cv in curves])
                ax.axhline(level_.mean(), linestyle="--", color="gray", label=f"{m} ({len(curves)})")
                ax.axhspan(level_.mean() - level_.std(), level_.mean() + level_.std(), color="gray", alpha=0.1)
                continue
            curves = [cv for cv in curves if max(c[0] for c in cv) > 0]
            mean, std = curve_mean_std(curves, grid)
            style = method_style(i)
            ax.plot(grid, mean, label=f"{m} ({len(curves)})", **style)
            ax.fill_between(grid, mean - std, mean + std, alpha=0.15, color=style["color"])
        ax.set_xlabel("training progress (ES: fraction of the iterations; MOPO: of the SAC epochs)")
        ax.set_ylabel("normalised score")
        ax.set_title(f"{env}-{level}")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")  # beside the data, never over it
        fig.tight_layout()
        path = out_dir / f"{env}-{level}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def alpha_statistics(metrics: list[dict]) -> dict | None:
    """α over a run's iterations (``metrics.csv`` rows): ``min``, ``max``, quartiles ``q25``/``q75`` and
    ``iqr``; ``None`` when the run logs no finite α.

    >>> alpha_statistics([{"alpha": str(a)} for a in (0.1, 0.2, 0.3, 0.4, 0.5)])["iqr"]
    0.2
    """
    import numpy as np

    alphas = np.array([float(r["alpha"]) for r in metrics if r.get("alpha") not in (None, "")])
    alphas = alphas[np.isfinite(alphas)]
    if alphas.size == 0:
        return None
    q25, q75 = np.quantile(alphas, [0.25, 0.75])
    return {"min": float(alphas.min()), "max": float(alphas.max()), "q25": float(q25), "q75": float(q75),
            "iqr": round(float(q75 - q25), 12)}


def alpha_table(runs: list[dict]) -> str:
    """Markdown: per task × method × seed, α's range and interquartile range over the iterations, and
    whether it is adaptive (IQR ≥ :data:`ADAPTIVE_IQR`), next to the start and final scores."""
    md = ["| dataset | env | method | seed | α min | α max | α IQR | adaptive | start score | final score |",
          "|---|---|---|---:|---:|---:|---:|:---:|---:|---:|"]
    order = {m: i for i, m in enumerate(_methods(runs))}
    for r in sorted(runs, key=lambda r: (r["level"], r["env"], order[r["algo"]], r["seed"])):
        if r["algo"] in WITHOUT_ALPHA:
            continue
        st = alpha_statistics(r.get("metrics", []))
        if st is None:
            continue
        md.append(f"| {r['level']} | {r['env']} | {r['algo']} | {r['seed']} | {st['min']:.3g} | {st['max']:.3g} | "
                  f"{st['iqr']:.3g} | {'yes' if st['iqr'] >= ADAPTIVE_IQR else 'no'} | "
                  f"{float(r['initial_score']):.1f} | {float(r['final_score']):.1f} |")
    return "\n".join(md)


def model_accuracy(model_return: float, real_return: float) -> float:
    """A, the model's prediction accuracy of the policy's return: ``1 − |M − E| / |E|`` (1: exact; 0: off
    by the whole real return; negative: off by more). ``M`` is the S-MDP return of θ from the dataset's
    start states, ``E`` the mean real return of θ.

    >>> model_accuracy(90.0, 100.0), model_accuracy(300.0, 100.0)
    (0.9, -1.0)
    """
    return 1.0 - abs(model_return - real_return) / max(abs(real_return), 1e-8)


def plot_model_accuracy(runs: list[dict], env: str, level: str, methods, path: str | Path) -> Path | None:
    """The paper's Figure 2 for one task: per method (mean ± std over seeds), E (real normalised score),
    M (model return of θ, normalised) and A (:func:`model_accuracy` of the returns) against iterations.
    Returns ``None`` when no run of ``methods`` has evaluations on the task."""
    import numpy as np

    from torchrl_bies.evaluation.plots import plt, save_figure

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    drawn = False
    for m in methods:
        rs = [r for r in runs if (r["env"], r["level"], r["algo"]) == (env, level, m) and r.get("metrics")]
        series = []
        for r in rs:
            ev = [row for row in r["metrics"] if row.get("eval_return") not in (None, "")]
            it = np.array([float(row["iteration"]) for row in ev])
            e = np.array([float(row["eval_score"]) for row in ev])
            mm = np.array([float(row["model_score"]) for row in ev])
            a = np.array([model_accuracy(float(row["model_return"]), float(row["eval_return"])) for row in ev])
            series.append((it, e, mm, a))
        if not series:
            continue
        n = min(len(s[0]) for s in series)
        it = series[0][0][:n]
        for ax, k, name in zip(axes, (1, 2, 3), ("E: real score", "M: model score of θ", "A = 1 − |M − E| / |E|")):
            ys = np.stack([s[k][:n] for s in series])
            ax.plot(it, ys.mean(0), marker="o", label=f"{m} ({len(series)})")
            ax.fill_between(it, ys.mean(0) - ys.std(0), ys.mean(0) + ys.std(0), alpha=0.2)
            ax.set_title(name)
            ax.set_xlabel("iteration")
            ax.grid(alpha=0.3)
        drawn = True
    if not drawn:
        plt.close(fig)
        return None
    axes[0].set_ylabel("normalised score")
    axes[2].set_ylim(-1.05, 1.05)
    axes[0].legend()
    fig.suptitle(f"{env}-{level}: real return (E), model return (M) and the model's accuracy (A)")
    return save_figure(fig, path)


_ENVS3 = ("halfcheetah", "hopper", "walker2d")
#: the paper's tables: ``title -> (tasks as (env, level), methods)``
PAPER_TABLES = {
    "Table 2: the 12 D4RL-style tasks": (
        [(e, lv) for lv in ("random", "medium", "medium-replay", "medium-expert") for e in _ENVS3],
        ["bc", "bies", "es_wp", "bies_no_bc", "como_cma_es", "mopo"]),
    "Table 3: BiES vs ES w/p on hopper and walker2d": (
        [(e, lv) for e in ("hopper", "walker2d") for lv in ("random", "medium", "medium-replay", "medium-expert",
                                                              "mixed")], ["bies", "es_wp"]),
    "Table 4: BC initialisation, with vs without": (
        [(e, lv) for lv in ("random", "medium", "medium-replay", "medium-expert", "mixed") for e in _ENVS3],
        ["bies", "bies_no_bc"]),
}


#: runs archived under another name with exactly the configuration of a method: the α study's winner became
#: ``algo=bies`` (the same config values, checked when it did), so its study runs are ``bies`` runs in the tables
SAME_AS = {"bies": ("bies_ars_alive_sgd",)}


def seed_runs(runs: list[dict], env: str, level: str, method: str) -> dict:
    """``{seed: run}`` of ``method`` on ``env-level``, one run per seed: the method's own run first, then a run
    of the same configuration (:data:`SAME_AS`)."""
    by_seed = {}
    for r in sorted((r for r in runs if (r["env"], r["level"]) == (env, level)
                     and (r["algo"] == method or r["algo"] in SAME_AS.get(method, ()))),
                    key=lambda r: r["algo"] != method):
        by_seed.setdefault(r.get("seed"), r)
    return by_seed


def seed_scores(runs: list[dict], env: str, level: str, method: str) -> list[float]:
    """Final scores of ``method`` on ``env-level``, one per seed (:func:`seed_runs`)."""
    return [float(r["final_score"]) for r in seed_runs(runs, env, level, method).values()]


#: the methods whose published numbers a paper table shows next to ours (columns ``paper: <method>``)
PAPER_METHODS = ("bies", "mopo", "como_cma_es")


def load_paper_numbers(path: str | Path) -> dict:
    """The paper's published numbers, typed once into a CSV with the header
    ``env,level,method,mean,std,source``: ``{(env, level, method): (mean, std)}``. ``std`` may be empty;
    ``source`` names the table of the paper each number comes from (it must not be empty).

    >>> import tempfile
    >>> f = Path(tempfile.mkdtemp()) / "paper.csv"
    >>> _ = f.write_text("env,level,method,mean,std,source\\nhopper,medium,bies,50.0,2.5,Table 2\\n")
    >>> load_paper_numbers(f)
    {('hopper', 'medium', 'bies'): (50.0, 2.5)}
    """
    numbers = {}
    with open(path) as f:
        reader = csv.DictReader(f)
        missing = {"env", "level", "method", "mean", "std", "source"} - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(sorted(missing))} "
                             "(header: env,level,method,mean,std,source)")
        for line, row in enumerate(reader, start=2):
            if not row["source"].strip():
                raise ValueError(f"{path}, line {line}: a published number needs its source (the paper's table)")
            numbers[(row["env"], row["level"], row["method"])] = (
                float(row["mean"]), float(row["std"]) if row["std"].strip() else None)
    return numbers


def paper_table(runs: list[dict], tasks, methods, paper: dict | None = None) -> str:
    """Markdown in a paper table's layout: one row per task in ``tasks`` (even those without runs), the
    dataset it used and its behaviour score, then one column per method, each cell ``mean ± std (n)``
    of the final normalised score; ``– (0)`` where a cell has no run yet, so no cell is dropped silently.
    With ``paper`` (:func:`load_paper_numbers`), a column ``paper: <m>`` per method of :data:`PAPER_METHODS`
    that is in ``methods`` follows, ``–`` where the paper's number was not transcribed.

    >>> print(paper_table([{"env": "hopper", "level": "medium", "algo": "bies", "final_score": 50.0,
    ...                     "dataset": "d/hopper/medium-v0", "dataset_score": 45.1}],
    ...                   [("hopper", "medium"), ("hopper", "random")], ["bies"],
    ...                   paper={("hopper", "medium", "bies"): (60.0, 3.0)}))
    | task | dataset | behaviour score | bies | paper: bies |
    |---|---|---:|---:|---:|
    | hopper-medium | d/hopper/medium-v0 | 45.1 | 50.0 (1) | 60.0 ± 3.0 |
    | hopper-random | – | – | – (0) | – |
    """
    published = [m for m in PAPER_METHODS if m in methods] if paper is not None else []
    md = ["| task | dataset | behaviour score | " + " | ".join([*methods, *(f"paper: {m}" for m in published)]) + " |",
          "|---|---|---:|" + "---:|" * (len(methods) + len(published))]
    for env, level in tasks:
        rs = [r for r in runs if (r["env"], r["level"]) == (env, level)]
        datasets = sorted({r.get("dataset") for r in rs if r.get("dataset")})
        scores = [float(r["dataset_score"]) for r in rs if r.get("dataset_score") is not None]
        cells = []
        for m in methods:
            cells.append(_seeds_cell(seed_scores(rs, env, level, m)))
        for m in published:
            mean, std = paper.get((env, level, m), (None, None))
            cells.append("–" if mean is None else f"{mean:.1f}" + ("" if std is None else f" ± {std:.1f}"))
        md.append(f"| {env}-{level} | {', '.join(datasets) or '–'} | "
                  f"{f'{scores[0]:.1f}' if scores else '–'} | " + " | ".join(cells) + " |")
    return "\n".join(md)


#: the paper's claims, each ``(claim, method, baseline, strict, tasks)``: ``strict`` claims (≫) hold where the
#: method's mean beats the baseline's by more than the larger seed std (beyond the seed spread), the others (≥)
#: where its mean is at least the baseline's
PAPER_CLAIMS = (
    ("BiES ≥ BC (Table 2)", "bies", "bc", False, PAPER_TABLES["Table 2: the 12 D4RL-style tasks"][0]),
    ("BiES ≫ ES w/p on hopper and walker2d (Table 3)", "bies", "es_wp", True,
     PAPER_TABLES["Table 3: BiES vs ES w/p on hopper and walker2d"][0]),
    ("BC initialisation ≫ none (Table 4)", "bies", "bies_no_bc", True,
     PAPER_TABLES["Table 4: BC initialisation, with vs without"][0]),
)


def claim_verdict(method: list[float], baseline: list[float], strict: bool) -> str:
    """``holds``, ``within spread`` (a strict claim whose mean is ahead but not by more than the larger seed
    std), ``one seed`` (a strict claim ahead where neither side has two seeds, so there is no spread to
    measure the lead against), ``fails`` or ``missing`` (a side without runs).

    >>> claim_verdict([90.0, 92.0], [40.0, 44.0], strict=True), claim_verdict([50.0, 60.0], [52.0], strict=True)
    ('holds', 'within spread')
    >>> claim_verdict([36.3], [32.9], strict=True), claim_verdict([36.3], [87.1], strict=True)
    ('one seed', 'fails')
    >>> claim_verdict([30.0], [35.0], strict=False), claim_verdict([], [35.0], strict=False)
    ('fails', 'missing')
    """
    if not method or not baseline:
        return "missing"
    (m, sm), (b, sb) = _mean_std(method), _mean_std(baseline)
    if not strict:
        return "holds" if m >= b else "fails"
    if m <= b:
        return "fails"
    if max(len(method), len(baseline)) < 2:
        return "one seed"
    return "holds" if m - b > max(sm, sb) else "within spread"


#: the methods every Table-2 task runs (issue #9); the medium-only baselines (COMO-CMA-ES, MOPO) are not among them
PROJECT_METHODS = ("bc", "bies", "es_wp", "bies_no_bc")


def _best_mean(runs: list[dict], covered: list, methods) -> str:
    """``"m1 x.x, m2 y.y, ...; BiES is <place>"``: the mean over ``covered`` tasks of each method's mean."""
    means = {m: sum(_mean_std(seed_scores(runs, e, lv, m))[0] for e, lv in covered) / len(covered)
             for m in methods}
    ranked = sorted(means, key=means.get, reverse=True)
    place = "first" if ranked[0] == "bies" else f"#{ranked.index('bies') + 1} of {len(ranked)}"
    return ", ".join(f"{m} {means[m]:.1f}" for m in ranked) + f"; BiES is {place}"


def claims_table(runs: list[dict]) -> str:
    """Markdown: for each of the paper's claims (:data:`PAPER_CLAIMS`), on how many of its tasks it holds,
    is ahead within the seed spread, is ahead on one seed only (no spread to judge a ≫ claim by), fails, or
    has no runs yet, and the tasks where it does not hold (method vs baseline mean, seeds); then the paper's
    "best mean over the 12 tasks" twice: over the tasks with BiES runs (the methods with runs on all of
    them), and over the tasks where every one of :data:`PROJECT_METHODS` has runs.

    >>> runs = [{"env": "hopper", "level": "medium", "algo": a, "seed": 0, "final_score": v}
    ...         for a, v in (("bies", 90.0), ("bc", 40.0), ("es_wp", 95.0))]
    >>> print(claims_table(runs).splitlines()[2])
    | BiES ≥ BC (Table 2) | 1 | 0 | 0 | 0 | 11 | – |
    """
    md = ["| claim | holds | within spread | ahead, one seed | fails | no runs | "
          "where it does not hold (method vs baseline, seeds) |",
          "|---|---:|---:|---:|---:|---:|---|"]
    for claim, method, baseline, strict, tasks in PAPER_CLAIMS:
        counts, where = dict.fromkeys(("holds", "within spread", "one seed", "fails", "missing"), 0), []
        for env, level in tasks:
            a, b = seed_scores(runs, env, level, method), seed_scores(runs, env, level, baseline)
            verdict = claim_verdict(a, b, strict)
            counts[verdict] += 1
            if verdict in ("fails", "within spread", "one seed"):
                where.append(f"{env}-{level} {_mean_std(a)[0]:.1f} vs {_mean_std(b)[0]:.1f} ({len(a)}/{len(b)})"
                             + ("" if verdict == "fails" else f" ({verdict})"))
        md.append(f"| {claim} | {counts['holds']} | {counts['within spread']} | {counts['one seed']} | "
                  f"{counts['fails']} | {counts['missing']} | {'; '.join(where) or '–'} |")
    tasks, methods = PAPER_TABLES["Table 2: the 12 D4RL-style tasks"]
    covered = [(e, lv) for e, lv in tasks if seed_scores(runs, e, lv, "bies")]
    compared = [m for m in methods if covered and all(seed_scores(runs, e, lv, m) for e, lv in covered)]
    if covered and len(compared) < 2:
        md.append(f"\nBest mean over the 12 tasks (Table 2): no other method has runs on every one of the "
                  f"{len(covered)} task(s) with BiES runs.")
    elif covered:
        left_out = [m for m in methods if m not in compared]
        md.append(f"\nBest mean over the 12 tasks (Table 2), over the {len(covered)} task(s) with BiES runs "
                  f"({', '.join(f'{e}-{lv}' for e, lv in covered)}): " + _best_mean(runs, covered, compared)
                  + (f" (left out, without runs on all of them: {', '.join(left_out)})" if left_out else "") + ".")
    else:
        md.append("\nBest mean over the 12 tasks (Table 2): no task has BiES runs yet.")
    full = [(e, lv) for e, lv in tasks if all(seed_scores(runs, e, lv, m) for m in PROJECT_METHODS)]
    if full and full != covered:
        md.append(f"\nOver the {len(full)} task(s) where every one of {', '.join(PROJECT_METHODS)} has runs "
                  f"({', '.join(f'{e}-{lv}' for e, lv in full)}): " + _best_mean(runs, full, PROJECT_METHODS) + ".")
    return "\n".join(md)
