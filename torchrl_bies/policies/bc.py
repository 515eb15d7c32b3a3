"""Behaviour cloning: θ₀ for BiES, fitted to the dataset's actions by MSE.

Example:
    >>> report = behavior_cloning(policy, data, BCConfig(steps=2000))  # doctest: +SKIP
    >>> report["holdout_loss"]  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import torch
from tqdm.auto import tqdm

from torchrl_bies.policies.mlp import MLPPolicy
from torchrl_bies.runtime import show_bars

if TYPE_CHECKING:  # policies/ sits below data/: the type only
    from torchrl_bies.data.offline import OfflineData

__all__ = ["BCConfig", "behavior_cloning"]


@dataclasses.dataclass
class BCConfig:
    steps: int = 20_000
    batch_size: int = 256
    lr: float = 1e-3
    holdout: int = 5_000  # held-out rows for the reported BC loss
    seed: int = 0


def behavior_cloning(policy: MLPPolicy, data: "OfflineData", cfg: BCConfig | None = None, device=None,
                     progress: bool = True) -> dict:
    """Fits ``policy`` to the dataset's actions in place; returns train and held-out MSE."""
    cfg = cfg or BCConfig()
    device = torch.device(device) if device is not None else policy.obs_mean.device
    g = torch.Generator().manual_seed(cfg.seed)
    rows = data.data
    n = rows.shape[0]
    perm = torch.randperm(n, generator=g)
    n_hold = min(cfg.holdout, n // 5)
    hold, train = perm[:n_hold], perm[n_hold:]
    obs = rows["observation"]
    act = rows["action"]
    opt = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    policy.train()
    bar = tqdm(range(cfg.steps), disable=not show_bars(progress), desc="behaviour cloning", unit="step")
    train_loss = float("nan")
    for step in bar:
        idx = train[torch.randint(len(train), (cfg.batch_size,), generator=g)]
        loss = (policy(obs[idx].to(device)) - act[idx].to(device)).pow(2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % 200 == 0 or step == cfg.steps - 1:
            train_loss = loss.item()
            bar.set_postfix(loss=f"{train_loss:.4f}")
    policy.eval()
    with torch.no_grad():
        holdout_loss = float((policy(obs[hold].to(device)) - act[hold].to(device)).pow(2).mean()) \
            if n_hold else float("nan")
    return {"train_loss": train_loss, "holdout_loss": holdout_loss, "steps": cfg.steps, "num_holdout": n_hold}
