"""Results tables and curves from run directories.

A run is a folder with ``summary.json`` (``env``, ``level``, ``algo``, ``seed``,
``final_score``) and ``metrics.csv`` (``eval_score`` per iteration or epoch),
as written by ``examples/bies.py`` and ``examples/mopo.py``. Rows are
dataset × environment × dataset id, columns methods, cells mean ± std over seeds of the
final (last-iteration) policy's normalised score. The seeds of a cell are the runs of one group
(:func:`run_group`: the same dataset id and configuration, :func:`torchrl_bies.run_identity.group_config_key`); a method run under
several configurations gets a column per configuration (:func:`method_labels`), and a second run of one
group and seed (a copied run folder) is dropped with a warning, never counted twice. The paper's own
tables and claims are :mod:`torchrl_bies.evaluation.paper`, the facts behind them
:mod:`torchrl_bies.evaluation.diagnosis`.

Example:
    >>> runs = collect_runs(["multirun/2026-12-12_10-00-00"])  # doctest: +SKIP
    >>> print(results_table(runs)[0])  # doctest: +SKIP
"""
from __future__ import annotations

import csv
import math
import re
import warnings
from collections import defaultdict
from pathlib import Path

from torchrl_bies.checkpoint import atomic_copy
from torchrl_bies.evaluation.summary import RunSummary

__all__ = ["edition_of", "collect_runs", "results_table", "details_table", "alpha_table", "alpha_statistics", "plot_task_curves",
           "plot_model_accuracy", "model_accuracy", "curve_mean_std", "METHOD_ORDER", "ADAPTIVE_IQR",
           "archive_run", "ARCHIVED_FILES", "mean_std", "seeds_cell", "WITHOUT_ALPHA", "without_alpha",
           "run_group", "method_labels", "mixed_groups"]

#: an MGDA weight is called adaptive when its interquartile range over the iterations is at least this
ADAPTIVE_IQR = 0.05

#: column order (methods not listed come after, alphabetically)
METHOD_ORDER = ["bc", "bies", "bies_paper", "es_wp", "es_wp_sgd", "bies_no_bc", "bies_paper_no_bc", "bies_fixed_alpha",
                "bies_l2_alive", "como_cma_es", "mopo", "mbpo"]


def _run_config_key(run_dir: Path, config_key) -> str | None:
    """``config_key`` of the run's ``.hydra/config.yaml``; ``None`` without one (an archived run) or without
    ``config_key``."""
    path = run_dir / ".hydra" / "config.yaml"
    if config_key is None or not path.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        return config_key(OmegaConf.load(path))
    except Exception as err:  # noqa: BLE001 - a damaged YAML file: say which
        raise ValueError(f"unreadable run config {path}: {err}") from err


def run_group(run: dict) -> tuple:
    """``(level, env, dataset id, algo, config key)``: the runs of one group differ by their seed only
    (``None`` where the run does not record its dataset id or config).

    >>> run_group({"env": "hopper", "level": "medium", "algo": "bies", "dataset": "d/hopper/medium-v0"})
    ('medium', 'hopper', 'd/hopper/medium-v0', 'bies', None)
    """
    return run["level"], run["env"], run.get("dataset"), run["algo"], run.get("config_key")


def _dataset(run: dict) -> str:
    return run.get("dataset") or "–"


def _config_tag(key: str | None) -> str:
    """A config key as labels show it: its first 8 characters, ``unrecorded`` for a run without a config."""
    return key[:8] if key else "unrecorded"


def method_labels(runs: list[dict]) -> dict[tuple, str]:
    """``{(algo, config key): label}``: the method's name, and where the runs of a method have more than one
    configuration, ``@`` and the first 8 characters of each one's config key (``@unrecorded``: runs without
    ``.hydra/config.yaml`` whose summary recorded no key either, as archived before it did), so no two
    configurations share a column.

    >>> method_labels([{"algo": "bies", "config_key": "a1b2c3d4e5f6a7b8"}, {"algo": "bies"}, {"algo": "bc"}])
    {('bies', None): 'bies@unrecorded', ('bies', 'a1b2c3d4e5f6a7b8'): 'bies@a1b2c3d4', ('bc', None): 'bc'}
    """
    keys = defaultdict(set)
    for r in runs:
        keys[r["algo"]].add(r.get("config_key"))
    return {(algo, k): algo if len(ks) == 1 else f"{algo}@{_config_tag(k)}"
            for algo, ks in keys.items() for k in sorted(ks, key=str)}


def edition_of(dataset: str | None) -> str | None:
    """The edition of one of the project's generated datasets (its version: ``v0`` the first, ``v1`` the second);
    ``None`` for any other id (D4RL's, Minari's, a local file's), which belongs to no edition of ours.

    >>> edition_of("torchrl_bies/hopper/medium-v1"), edition_of("torchrl_bies/hopper/linear-noise10pct-n200000-v0")
    ('v1', 'v0')
    >>> edition_of("mujoco/hopper/medium-v0"), edition_of("hopper-medium-v2"), edition_of(None)
    (None, None, None)
    """
    match = re.fullmatch(r"torchrl_bies/[^/]+/.+-(v\d+)", dataset or "")
    return match.group(1) if match else None


def mixed_groups(runs: list[dict]) -> list[str]:
    """Per task × method whose runs belong to more than one group (dataset id or configuration), a
    description of its groups; empty when every task × method has one (what the paper's tables need).

    >>> runs = [{"env": "hopper", "level": "medium", "algo": "bies", "dataset": d, "config_key": "a1b2c3d4e5"}
    ...         for d in ("d/medium-v0", "d/medium-n20000-v0")]
    >>> mixed_groups(runs)
    ['hopper-medium bies: d/medium-n20000-v0 @a1b2c3d4, d/medium-v0 @a1b2c3d4']
    """
    groups = defaultdict(set)
    for r in runs:
        groups[(r["env"], r["level"], r["algo"])].add((_dataset(r), _config_tag(r.get("config_key"))))
    return [f"{env}-{level} {algo}: " + ", ".join(f"{d} @{k}" for d, k in sorted(gs))
            for (env, level, algo), gs in sorted(groups.items()) if len(gs) > 1]


def collect_runs(dirs, config_key=None) -> list[dict]:
    """Every run (``summary.json``, read as a :class:`~torchrl_bies.evaluation.summary.RunSummary`) under the
    given folders, as the dict of its summary with its metrics rows and its config key attached (``config_key``
    of the summary: :func:`torchrl_bies.run_identity.group_config_key` of the run's config, recorded at run time;
    for a run from before summaries recorded it, ``config_key(cfg)`` of its ``.hydra/config.yaml`` when a
    function is given — ``examples/results.py`` passes ``group_config_key`` — else ``None``).

    A second run of the same group (:func:`run_group`) and seed, e.g. a copy of a run folder, is dropped with
    a warning naming both: the first found is kept (the folders in the order given, each searched in path
    order), so no seed counts twice.
    """
    runs, seen = [], {}
    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise FileNotFoundError(f"no such run directory: {d}")
        for path in sorted(d.rglob("summary.json")):
            summary = RunSummary.read(path).to_dict()
            metrics = path.parent / "metrics.csv"
            summary["metrics"] = _rows(metrics) if metrics.is_file() else []
            summary["curve"] = _curve(metrics) if metrics.is_file() else []
            if summary.get("initial_score") is not None:  # θ₀'s evaluation (BC) starts the curve
                summary["curve"].insert(0, (0.0, float(summary["initial_score"])))
            summary["path"] = str(path.parent)
            summary["config_key"] = summary.get("config_key") or _run_config_key(path.parent, config_key)
            key = (*run_group(summary), summary.get("seed"))
            if key in seen:
                warnings.warn(f"duplicate run (same dataset, config and seed {summary.get('seed')}): keeping "
                              f"{seen[key]}, dropping {path.parent}", stacklevel=2)
                continue
            seen[key] = summary["path"]
            runs.append(summary)
    if not runs:
        raise ValueError(f"no runs found under {', '.join(map(str, dirs))} (looked for */summary.json)")
    return runs


#: what a run's archive keeps (the tables and curves read nothing else): its summary and metrics; its plots are
#: generated from them (``examples/results.py``), never archived
ARCHIVED_FILES = ("summary.json", "metrics.csv")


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


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and population std (the tables' std over seeds).

    >>> mean_std([1.0, 3.0])
    (2.0, 1.0)
    """
    m = sum(values) / len(values)
    return m, math.sqrt(sum((v - m) ** 2 for v in values) / len(values))


def _methods(runs) -> list[str]:
    """The method labels (:func:`method_labels`) in :data:`METHOD_ORDER`, the others after, alphabetically."""
    rank = {m: i for i, m in enumerate(METHOD_ORDER)}
    return sorted(set(method_labels(runs).values()),
                  key=lambda label: (rank.get(label.split("@")[0], len(rank)), label))


def _labeller(runs):
    """``run -> its method label`` (:func:`method_labels` of ``runs``)."""
    labels = method_labels(runs)
    return lambda r: labels[(r["algo"], r.get("config_key"))]


def results_table(runs: list[dict]) -> tuple[str, list[list[str]]]:
    """``(markdown, csv_rows)``: dataset × env × dataset id rows, method columns (one per configuration,
    :func:`method_labels`), final score mean ± std (n seeds)."""
    label = _labeller(runs)
    cells = defaultdict(list)
    for r in runs:
        cells[(r["level"], r["env"], _dataset(r), label(r))].append(float(r["final_score"]))
    methods = _methods(runs)
    tasks = sorted({(r["level"], r["env"], _dataset(r)) for r in runs})
    md = ["| dataset | env | dataset id | " + " | ".join(methods) + " |", "|---|---|---|" + "---:|" * len(methods)]
    rows = [["dataset", "env", "dataset_id"] + [f"{m}_{s}" for m in methods for s in ("mean", "std", "n")]]
    for level, env, dataset in tasks:
        line, row = [], [level, env, "" if dataset == "–" else dataset]
        for m in methods:
            vals = cells.get((level, env, dataset, m))
            if vals:
                mean, std = mean_std(vals)
                line.append(seeds_cell(vals))
                row += [f"{mean:.3f}", f"{std:.3f}", str(len(vals))]
            else:
                line.append("–")
                row += ["", "", "0"]
        md.append(f"| {level} | {env} | {dataset} | " + " | ".join(line) + " |")
        rows.append(row)
    return "\n".join(md), rows


#: methods whose summaries carry no meaningful MGDA weight (single objective, or not an ES on (J^r, J^q))
WITHOUT_ALPHA = {"bc", "como_cma_es", "mopo", "mbpo"}


def without_alpha(algo: str) -> bool:
    """Whether ``algo`` has no MGDA weight: one of :data:`WITHOUT_ALPHA` or an ES w/p (``es_wp*``, one objective),
    or its run without BC (``<name>_no_bc``, the name ``algo/bc=none`` gives a method).

    >>> without_alpha("es_wp_sgd_no_bc"), without_alpha("es_wp_adam_crn"), without_alpha("bies_no_bc")
    (True, True, False)
    """
    base = algo.removesuffix("_no_bc")
    return base in WITHOUT_ALPHA or base.startswith("es_wp")

#: stage wall times of ``summary.json["times"]`` shown by :func:`details_table` (seconds)
STAGES = ("data_s", "smdp_s", "bc_s", "es_s")


def _finite(values: list) -> list[float]:
    return [float(v) for v in values if v is not None and not math.isnan(float(v))]


def _cell(values: list) -> str:
    vals = _finite(values)
    if not vals:
        return "–"
    mean, std = mean_std(vals)
    return f"{mean:.1f} ± {std:.1f}" if len(vals) > 1 else f"{mean:.1f}"


def seeds_cell(values: list) -> str:
    """``mean ± std (n)`` over seeds; one seed has no spread, so ``mean (1)``; ``– (0)`` without runs.

    >>> seeds_cell([90.0, 92.0]), seeds_cell([36.3]), seeds_cell([])
    ('91.0 ± 1.0 (2)', '36.3 (1)', '– (0)')
    """
    return f"{_cell(values)} ({len(_finite(values))})"


def details_table(runs: list[dict]) -> str:
    """Markdown: one row per task × method, mean ± std over seeds of the starting score (BC for the
    BC-initialised methods), final and best scores, model return of the final θ, the MGDA weight α and
    the wall time of each stage (``data``, ``smdp``, ``bc``, ``es``; a MOPO run reports its total)."""
    label = _labeller(runs)
    groups = defaultdict(list)
    for r in runs:
        groups[(r["level"], r["env"], _dataset(r), label(r))].append(r)
    order = {m: i for i, m in enumerate(_methods(runs))}
    md = ["| dataset | env | dataset id | method | seeds | start score | final score | best score | model return | "
          "α mean | " + " | ".join(f"{st[:-2]} [s]" for st in STAGES) + " | total [s] |",
          "|---|---|---|---|---:|" + "---:|" * (6 + len(STAGES))]
    for (level, env, dataset, method), rs in sorted(groups.items(), key=lambda kv: (*kv[0][:3], order[kv[0][3]])):
        times = [r.get("times") or {} for r in rs]
        totals = [sum(t.values()) if t else r.get("wall_time_s") for t, r in zip(times, rs)]
        line = [level, env, dataset, method, str(len(rs)), _cell([r.get("initial_score") for r in rs]),
                _cell([r["final_score"] for r in rs]), _cell([r.get("best_score") for r in rs]),
                _cell([r.get("model_return") for r in rs]),
                _cell([r.get("alpha_mean") for r in rs]) if not without_alpha(rs[0]["algo"]) else "–",
                *(_cell([t.get(st) for t in times]) for st in STAGES), _cell(totals)]
        md.append("| " + " | ".join(line) + " |")
    return "\n".join(md)


def safeguard_table(runs: list[dict]) -> str:
    """Markdown: per task × method × seed with ES iterations, the final score next to the score of the θ the
    model-only rule :func:`~torchrl_bies.deploy.uncertainty_stop` deploys (its iteration, and where θ's model
    disagreement crossed the threshold); then the mean of both per task × method."""
    from torchrl_bies.deploy import SAFEGUARD_FACTOR, uncertainty_stop

    label = _labeller(runs)
    order = {m: i for i, m in enumerate(_methods(runs))}
    md = [f"| dataset | env | method | seed | start score | final score | deployed score | deployed θ of iteration | "
          f"disagreement × {SAFEGUARD_FACTOR:g} at |", "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    groups = defaultdict(list)
    for r in sorted(runs, key=lambda r: (r["level"], r["env"], _dataset(r), order[label(r)], r["seed"])):
        dep = uncertainty_stop(r.get("metrics") or [], r.get("initial_score"))
        if dep is None or dep["score"] is None:
            continue
        groups[(r["level"], r["env"], _dataset(r), label(r))].append((float(r["final_score"]), float(dep["score"])))
        md.append(f"| {r['level']} | {r['env']} | {label(r)} | {r['seed']} | {float(r['initial_score']):.1f} | "
                  f"{float(r['final_score']):.1f} | {float(dep['score']):.1f} | {dep['iteration']} | "
                  f"{'–' if dep['crossed_at'] is None else dep['crossed_at']} |")
    md += ["", "| dataset | env | dataset id | method | seeds | final score | deployed score |",
           "|---|---|---|---|---:|---:|---:|"]
    for (level, env, dataset, method), pairs in groups.items():
        md.append(f"| {level} | {env} | {dataset} | {method} | {len(pairs)} | {_cell([a for a, _ in pairs])} | "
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
    (:func:`method_labels`; and per dataset id, named after it, where the task's runs used several), mean over
    seeds, shaded ± std."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    label, methods = _labeller(runs), _methods(runs)
    paths = []
    for level, env in sorted({(r["level"], r["env"]) for r in runs}):
        fig, ax = plt.subplots(figsize=(9, 4.5))
        datasets = sorted({_dataset(r) for r in runs if (r["level"], r["env"]) == (level, env)})
        # a method's style is the same on every task; a task's second dataset draws its lines in other styles
        for i, (d, method) in enumerate((d, method) for d in datasets for method in methods):
            curves = [r["curve"] for r in runs if r["curve"]
                      and (r["level"], r["env"], _dataset(r), label(r)) == (level, env, d, method)]
            if not curves:
                continue
            m = method if len(datasets) == 1 else f"{method} {d}"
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
    label = _labeller(runs)
    order = {m: i for i, m in enumerate(_methods(runs))}
    for r in sorted(runs, key=lambda r: (r["level"], r["env"], _dataset(r), order[label(r)], r["seed"])):
        if without_alpha(r["algo"]):
            continue
        st = alpha_statistics(r.get("metrics", []))
        if st is None:
            continue
        md.append(f"| {r['level']} | {r['env']} | {label(r)} | {r['seed']} | {st['min']:.3g} | {st['max']:.3g} | "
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
    Returns ``None`` when no run of ``methods`` has evaluations on the task. A method run under several
    configurations or datasets has a line per group (:func:`method_labels`, and the dataset id)."""
    import numpy as np

    from torchrl_bies.evaluation.plots import plt, save_figure

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    drawn = False
    label = _labeller(runs)
    task = [r for r in runs if (r["env"], r["level"]) == (env, level) and r.get("metrics")]
    several = len({_dataset(r) for r in task}) > 1
    groups = [group for m in methods for group in sorted({(label(r), _dataset(r)) for r in task if r["algo"] == m})]
    for method, d in groups:
        rs = [r for r in task if (label(r), _dataset(r)) == (method, d)]
        m = f"{method} {d}" if several else method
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
