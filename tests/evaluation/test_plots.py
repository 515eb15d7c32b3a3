"""The run plots: the population cloud stays readable when a few candidates leave the data."""
import matplotlib.image as mpimg
import numpy as np

from torchrl_bies.evaluation.plots import plot_population_cloud, q_axis_linthresh


def test_q_axis_symlog_only_for_heavy_tails():
    bulk = list(-np.linspace(1e-3, 3e-3, 50))
    assert q_axis_linthresh(bulk) is None  # a linear axis shows these fine
    assert q_axis_linthresh([*bulk, -5.0]) == np.median(np.abs([*bulk, -5.0]))
    assert q_axis_linthresh([0.0, 0.0, -1.0]) is None  # median 0: no sensible linear range
    assert q_axis_linthresh([]) is None


def test_population_cloud_with_front_and_outliers(tmp_path):
    rng = np.random.default_rng(0)
    clouds = [{"iteration": it, "J_r": list(rng.uniform(0, 3000, 24)), "J_q": [*(-rng.uniform(0, 0.02, 23)), -13.0],
               "front_J_r": [500.0, 2000.0, 3000.0], "front_J_q": [-1e-4, -5e-3, -1e-2],
               "theta_J_r": 2000.0, "theta_J_q": -5e-3} for it in (1, 50, 100)]
    path = plot_population_cloud(clouds, tmp_path / "cloud.png", title="t")
    image = mpimg.imread(path)
    assert image.ndim == 3 and image.shape[0] > 100
