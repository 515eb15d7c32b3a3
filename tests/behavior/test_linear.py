"""Linear behaviours: the least-squares clone, the seeded random search, the noisy collection."""
import gymnasium as gym
import numpy as np
import torch

from torchrl_bies.behavior.linear import fit_linear, random_search
from torchrl_bies.behavior.collect import LinearBehavior


def test_fit_linear_recovers_a_linear_map():
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(400, 4, generator=g)
    w_true = torch.randn(2, 4, generator=g)
    w, b = fit_linear(obs, obs @ w_true.T - 0.7, ridge=0.0)
    np.testing.assert_allclose(w, w_true.numpy(), atol=1e-6)
    np.testing.assert_allclose(b, [-0.7, -0.7], atol=1e-6)


def test_linear_behavior_stays_in_bounds_and_is_seeded():
    space = gym.spaces.Box(-1.0, 1.0, (3,))
    beh = LinearBehavior(np.full((3, 2), 10.0), np.zeros(3), noise_std=0.5)
    obs = np.ones((5, 2))
    a1 = beh(obs, space, [np.random.default_rng(k) for k in range(5)])
    a2 = beh(obs, space, [np.random.default_rng(k) for k in range(5)])
    assert np.array_equal(a1, a2) and a1.max() <= 1.0 and a1.min() >= -1.0 and a1.dtype == np.float32


def test_random_search_is_deterministic():
    w, b = np.zeros((3, 11)), np.zeros(3)
    runs = [random_search("hopper", w, b, target=1e9, seed=3, directions=2, elites=1, max_iterations=5)
            for _ in range(2)]
    assert np.array_equal(runs[0][0], runs[1][0]) and runs[0][2] == runs[1][2]
    assert not np.array_equal(runs[0][0], w)  # it moved
