"""PNG plots of a BiES run: E/M learning curves and the (J^r, J^q) population cloud.

Example:
    >>> plot_learning_curves(history, "curves.png")  # doctest: +SKIP
"""
from __future__ import annotations

import math
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_learning_curves", "plot_population_cloud", "q_axis_linthresh", "save_figure"]


def save_figure(fig, path: str | Path) -> Path:
    """Writes ``fig`` as a PNG (parents created) and closes it."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_learning_curves(history: list[dict], path: str | Path, title: str = "",
                         initial: dict | None = None) -> Path:
    """E (real-env normalised score) and M (model return of θ, normalised) per iteration, and α.

    ``initial`` (``{"score_mean", "score_std"}``, the evaluation of θ₀, e.g. the BC policy) is drawn
    at iteration 0, so a run that ends below its starting point shows it."""
    it = [h["iteration"] for h in history]
    fig, (ax, ax_a) = plt.subplots(2, 1, figsize=(7, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax.plot(it, [h["model_score"] for h in history], label="M: model return of θ (normalised)", color="tab:blue")
    ev = [(h["iteration"], h["eval_score"], h.get("eval_score_std", 0.0)) for h in history
          if h.get("eval_score") is not None]
    if initial is not None:
        ev.insert(0, (0, initial["score_mean"], initial.get("score_std", 0.0)))
    if ev:
        x, y, s = zip(*ev)
        ax.errorbar(x, y, yerr=s, label="E: real return (normalised)", color="tab:red", marker="o", capsize=3)
    ax.set_ylabel("normalised score")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax_a.plot(it, [h["alpha"] for h in history], color="tab:green")
    ax_a.set_ylabel("α")
    ax_a.set_xlabel("iteration")
    ax_a.set_ylim(-0.05, 1.05)
    ax_a.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_population_cloud(clouds: list[dict], path: str | Path, title: str = "") -> Path:
    """Scatter of the candidates' (J^r, J^q) for recorded iterations, coloured by iteration, θ marked."""
    fig, ax = plt.subplots(figsize=(7, 5))
    cmap = plt.get_cmap("viridis")
    n = max(len(clouds) - 1, 1)
    for k, c in enumerate(clouds):
        colour = cmap(k / n)
        ax.scatter(c["J_r"], c["J_q"], s=6, color=colour, alpha=0.4)
        if "front_J_r" in c:  # a multi-objective searcher's front (its kernels' own estimates)
            order = sorted(range(len(c["front_J_r"])), key=lambda i: c["front_J_r"][i])
            ax.plot([c["front_J_r"][i] for i in order], [c["front_J_q"][i] for i in order], color=colour,
                    marker="s", markersize=3, linewidth=1)
        ax.scatter([c["theta_J_r"]], [c["theta_J_q"]], s=60, color=colour, marker="*", edgecolor="k",
                   linewidth=0.5, label=f"θ at iteration {c['iteration']}" if k in (0, len(clouds) - 1) else None)
    ax.set_xlabel("J^r (model return)")
    linthresh = q_axis_linthresh([v for c in clouds for v in (*c["J_q"], *c.get("front_J_q", ()), c["theta_J_q"])
                                  if math.isfinite(v)])  # diverged candidates (-inf) are not drawn
    if linthresh is None:
        ax.set_ylabel("J^q (uncertainty, higher is more certain)")
    else:  # a few off-data candidates would squash the cloud and the front into a line at 0
        ax.set_yscale("symlog", linthresh=linthresh)
        ax.set_ylabel("J^q (uncertainty, higher is more certain; symlog)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    if clouds:  # the colour of a point is its iteration
        iters = [c["iteration"] for c in clouds]
        bar = fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(min(iters), max(iters) + 1e-9)), ax=ax)
        bar.set_label("iteration")
    return save_figure(fig, path)


def q_axis_linthresh(values, spread: float = 20.0) -> float | None:
    """The linear range of a symlog J^q axis, or ``None`` for a linear axis.

    J^q is heavy-tailed: candidates that leave the data have disagreements orders of magnitude
    larger than the rest. When the largest |J^q| exceeds ``spread`` × the median |J^q|, the axis
    is symlog, linear up to the median.

    Example:
        >>> q_axis_linthresh([-1e-3, -2e-3, -3e-3, -5.0])
        0.0025
        >>> q_axis_linthresh([-1.0, -2.0, -3.0]) is None
        True
    """
    mags = [abs(float(v)) for v in values if v == v]  # NaN-free
    if not mags:
        return None
    median = statistics.median(mags)
    if median <= 0 or max(mags) <= spread * median:
        return None
    return median
