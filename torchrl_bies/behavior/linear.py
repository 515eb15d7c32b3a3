"""Linear behaviour policies ``a = clip(W s + b)``: a least-squares behaviour clone and a small random search.

They give datasets of another kind than the SAC snapshots (``scripts/linear_dataset.py``).

Example:
    >>> import torch
    >>> obs = torch.randn(500, 3)
    >>> w, b = fit_linear(obs, obs @ torch.tensor([[1.0, -2.0, 0.5]]).T + 0.3, ridge=0.0)
    >>> [round(x, 3) for x in w[0].tolist()], round(float(b[0]), 3)
    ([1.0, -2.0, 0.5], 0.3)
"""
from __future__ import annotations

import numpy as np
import torch

from torchrl_bies.seeding import EVAL_SEED_OFFSET
from torchrl_bies.tasks import gym_make, normalized_score

__all__ = ["fit_linear", "episode_return", "random_search"]


def fit_linear(obs: torch.Tensor, act: torch.Tensor, ridge: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Ridge least squares ``act ≈ obs W^T + b``; returns ``(W [act, obs], b [act])``."""
    x = torch.cat([obs.double(), torch.ones(obs.shape[0], 1, dtype=torch.float64)], -1)
    gram = x.T @ x + ridge * x.shape[0] * torch.eye(x.shape[1], dtype=torch.float64)
    coef = torch.linalg.solve(gram, x.T @ act.double())  # [obs + 1, act]
    return coef[:-1].T.numpy(), coef[-1].numpy()


def episode_return(env, weight: np.ndarray, bias: np.ndarray, seed: int, max_steps: int = 1000) -> float:
    """Undiscounted return of the deterministic linear policy in one episode."""
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(max_steps):
        obs, r, term, trunc, _ = env.step(np.clip(weight @ obs + bias, -1.0, 1.0))
        total += r
        if term or trunc:
            break
    return total


def random_search(env_name: str, weight: np.ndarray, bias: np.ndarray, target: float, seed: int,
                  directions: int = 8, elites: int = 4, nu: float = 0.02, step: float = 0.02,
                  max_iterations: int = 300) -> tuple[np.ndarray, np.ndarray, float]:
    """Antithetic random search on ``[W, b]`` until the mean normalised score over 5 episodes reaches
    ``target``; returns ``(W, b, score)``."""
    env = gym_make(env_name)
    rng = np.random.default_rng(seed)
    theta = np.concatenate([weight, bias[:, None]], 1)

    def ret(t, s):
        return episode_return(env, t[:, :-1], t[:, -1], s)

    def score(t):
        return float(normalized_score(env_name, np.mean([ret(t, EVAL_SEED_OFFSET + i) for i in range(5)])))

    current = score(theta)
    for it in range(max_iterations):
        if current >= target:
            break
        delta = rng.standard_normal((directions, *theta.shape))
        seeds = rng.integers(1 << 30, size=directions)
        plus = np.array([ret(theta + nu * d, int(s)) for d, s in zip(delta, seeds)])
        minus = np.array([ret(theta - nu * d, int(s)) for d, s in zip(delta, seeds)])
        top = np.argsort(-np.maximum(plus, minus))[:elites]
        spread = np.concatenate([plus[top], minus[top]]).std()
        if spread > 0:
            theta = theta + step / (elites * spread) * np.tensordot(plus[top] - minus[top], delta[top], 1)
        if it % 5 == 4:
            current = score(theta)
            print(f"random search iteration {it + 1}: score {current:.1f}", flush=True)
    env.close()
    return theta[:, :-1], theta[:, -1], current
