"""The run plots: the population cloud stays readable when a few candidates leave the data, and each plot draws
the data it is given, under the labels it promises."""
import matplotlib.image as mpimg
import numpy as np
import pytest

from torchrl_bies.evaluation import plots
from torchrl_bies.evaluation.plots import plot_learning_curves, plot_population_cloud, q_axis_linthresh


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plot functions save, kept for inspection (``save_figure`` still writes and closes them)."""
    figures, save = [], plots.save_figure

    def keep(fig, path):
        figures.append(fig)
        return save(fig, path)

    monkeypatch.setattr(plots, "save_figure", keep)
    return figures


def test_q_axis_symlog_only_for_heavy_tails():
    bulk = list(-np.linspace(1e-3, 3e-3, 50))
    assert q_axis_linthresh(bulk) is None  # a linear axis shows these fine
    assert q_axis_linthresh([*bulk, -5.0]) == np.median(np.abs([*bulk, -5.0]))
    assert q_axis_linthresh([0.0, 0.0, -1.0]) is None  # median 0: no sensible linear range
    assert q_axis_linthresh([]) is None


def _clouds(outlier: float):
    rng = np.random.default_rng(0)
    return [{"iteration": it, "J_r": list(rng.uniform(0, 3000, 24)), "J_q": [*(-rng.uniform(0, 0.02, 23)), outlier],
             "front_J_r": [2000.0, 500.0, 3000.0], "front_J_q": [-5e-3, -1e-4, -1e-2],
             "theta_J_r": 2000.0, "theta_J_q": -5e-3} for it in (1, 50, 100)]


def _bulk_height(ax, cloud) -> float:
    """The share of the axes' height the cloud's bulk (all candidates but the last) spans on screen."""
    y = ax.transData.transform(np.column_stack([cloud["J_r"][:-1], cloud["J_q"][:-1]]))[:, 1]
    return (y.max() - y.min()) / ax.bbox.height


def test_population_cloud_with_front_and_outliers(tmp_path, drawn):
    clouds = _clouds(outlier=-13.0)
    path = plot_population_cloud(clouds, tmp_path / "cloud.png", title="hopper-medium seed 0")
    image = mpimg.imread(path)
    assert image.ndim == 3 and image.shape[0] > 100
    fig, = drawn
    ax, bar = fig.axes
    assert ax.get_title() == "hopper-medium seed 0" and ax.get_xlabel() == "J^r (model return)"
    assert ax.get_yscale() == "symlog" and "symlog" in ax.get_ylabel()  # one candidate at -13 squashes nothing
    assert _bulk_height(ax, clouds[0]) > 0.2
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["θ at iteration 1", "θ at iteration 100"]
    assert bar.get_ylabel() == "iteration"
    candidates = [c for c in ax.collections if len(c.get_offsets()) == 24]  # the clouds, in order
    assert len(candidates) == 3
    for cloud, points in zip(clouds, candidates):
        np.testing.assert_allclose(points.get_offsets(), np.column_stack([cloud["J_r"], cloud["J_q"]]))
    front = ax.get_lines()[0]  # drawn from low to high J^r, whatever order the searcher gave it in
    assert list(front.get_xdata()) == [500.0, 2000.0, 3000.0] and list(front.get_ydata()) == [-1e-4, -5e-3, -1e-2]


def test_population_cloud_without_outliers_keeps_a_linear_axis(tmp_path, drawn):
    clouds = _clouds(outlier=-0.015)
    plot_population_cloud(clouds, tmp_path / "cloud.png")
    ax = drawn[0].axes[0]
    assert ax.get_yscale() == "linear" and "symlog" not in ax.get_ylabel()
    assert _bulk_height(ax, clouds[0]) > 0.5


def test_learning_curves_draw_m_e_and_alpha_from_the_history(tmp_path, drawn):
    history = [{"iteration": 1, "model_score": 30.0, "eval_score": None, "alpha": 0.2},
               {"iteration": 2, "model_score": 35.0, "eval_score": 41.0, "eval_score_std": 2.0, "alpha": 0.6}]
    plot_learning_curves(history, tmp_path / "curves.png", "hopper-medium",
                         initial={"score_mean": 28.0, "score_std": 1.0})
    ax, ax_alpha = drawn[0].axes
    assert ax.get_title() == "hopper-medium" and ax_alpha.get_xlabel() == "iteration"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["M: model return of θ (normalised)",
                                                                  "E: real return (normalised)"]
    model, real = ax.get_lines()[:2]
    assert list(model.get_xdata()) == [1, 2] and list(model.get_ydata()) == [30.0, 35.0]
    assert list(real.get_xdata()) == [0, 2] and list(real.get_ydata()) == [28.0, 41.0]  # θ₀ at 0, no eval at 1
    assert list(ax_alpha.get_lines()[0].get_ydata()) == [0.2, 0.6]
