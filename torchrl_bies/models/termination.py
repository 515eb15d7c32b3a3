"""Termination functions from Gymnasium MuJoCo v5's health checks, on the next observation.

Pure functions ``fn(obs, action, next_obs) -> terminated`` of shape
``[..., 1]`` (bool), vectorised over any batch shape. A row whose prediction
is not finite terminates. Observations exclude the x position (v5 default), so
``obs[0]`` is the torso height z and ``obs[1]`` its angle.

- hopper: healthy iff ``z > 0.7``, ``|angle| < 0.2`` and every entry of
  ``obs[1:]`` in ``(−100, 100)`` (v5 checks ``state_vector()[2:]``, i.e.
  ``qpos[2:]`` and the unclipped ``qvel``; the observation clips velocities to
  ±10, so the velocity part of that check can only differ on the rare rows
  where |qvel| > 100). The often copied ``np.abs(x < 100)`` of MOPO /
  OfflineRL-Kit is a bug; this is the check as Gymnasium does it.
- walker2d: healthy iff ``0.8 < z < 2.0`` and ``−1 < angle < 1``.
- halfcheetah: never terminates.

Example:
    >>> import torch
    >>> nxt = torch.tensor([[1.2, 0.0] + [0.0] * 9, [0.5, 0.0] + [0.0] * 9])
    >>> hopper(None, None, nxt).squeeze(-1).tolist()
    [False, True]
"""
from __future__ import annotations

from typing import Callable

import torch

from torchrl_bies.tasks import check_env

__all__ = ["hopper", "walker2d", "halfcheetah", "get_termination_fn", "TERMINATION_FNS"]


def _nonfinite(next_obs: torch.Tensor) -> torch.Tensor:
    return ~torch.isfinite(next_obs).all(-1)


def hopper(obs, action, next_obs: torch.Tensor) -> torch.Tensor:
    """Hopper-v5 ``terminated`` from the next observation."""
    z, angle = next_obs[..., 0], next_obs[..., 1]
    state = next_obs[..., 1:]
    # |x| < c is -c < x < c exactly (negation is exact; NaN fails both): fewer ops in the simulator's inner loop
    healthy = (z > 0.7) & (angle.abs() < 0.2) & (state.abs() < 100).all(-1)
    return (~healthy | _nonfinite(next_obs)).unsqueeze(-1)


def walker2d(obs, action, next_obs: torch.Tensor) -> torch.Tensor:
    """Walker2d-v5 ``terminated`` from the next observation."""
    z, angle = next_obs[..., 0], next_obs[..., 1]
    healthy = (z > 0.8) & (z < 2.0) & (angle.abs() < 1.0)
    return (~healthy | _nonfinite(next_obs)).unsqueeze(-1)


def halfcheetah(obs, action, next_obs: torch.Tensor) -> torch.Tensor:
    """HalfCheetah-v5 never terminates (only non-finite predictions do)."""
    return _nonfinite(next_obs).unsqueeze(-1)


TERMINATION_FNS: dict[str, Callable] = {"hopper": hopper, "walker2d": walker2d, "halfcheetah": halfcheetah}


def get_termination_fn(env: str) -> Callable:
    """The termination function of a short env name."""
    return TERMINATION_FNS[check_env(env)]
