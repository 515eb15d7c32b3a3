"""Factories from Hydra config slices to objects (``make_*(cfg.<group>, ...)``).

Each takes only its slice of the config and never mutates it.

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"level": "random", "source": "generated", "dataset_id": None, "path": None,
    ...                         "num_steps": 1000, "seed": 0, "nonfinite": "raise"})
    >>> data = make_offline_data("hopper", cfg, progress=False)  # doctest: +SKIP
"""
from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from torchrl_bies.data import OfflineData, load_offline_data
from torchrl_bies.models import EnsembleConfig, GaussianEnsemble, TrainConfig

__all__ = ["make_offline_data", "make_smdp_model", "ensemble_configs"]


def make_offline_data(env: str, cfg: DictConfig, progress: bool = True) -> OfflineData:
    """The offline dataset of ``cfg.data`` for ``env``."""
    return load_offline_data(env, cfg.level, cfg.source, dataset_id=cfg.dataset_id, path=cfg.path,
                             seed=cfg.seed, num_steps=cfg.num_steps, nonfinite=cfg.nonfinite, progress=progress)


def ensemble_configs(cfg: DictConfig, seed: int) -> tuple[EnsembleConfig, TrainConfig]:
    """``(EnsembleConfig, TrainConfig)`` from ``cfg.model``; the training seed is the run's seed."""
    ens = OmegaConf.to_container(cfg.ensemble, resolve=True)
    train = OmegaConf.to_container(cfg.train, resolve=True)
    return EnsembleConfig(**ens), TrainConfig(**train, seed=seed)


def make_smdp_model(cfg: DictConfig, data: OfflineData, seed: int, device: str = "cpu",
                    progress: bool = True) -> tuple[GaussianEnsemble, dict]:
    """The S-MDP ensemble of ``data`` (trained, or loaded from the cache) from ``cfg.model``."""
    model_cfg, train_cfg = ensemble_configs(cfg, seed)
    return GaussianEnsemble.fit(data, train_cfg, model_cfg, device=device, progress=progress, cache=cfg.cache)
