"""The experiments' Hydra configs, shipped inside the package (``torchrl_bies/conf``).

``examples/bies.py`` and the other scripts compose them with Hydra's command line; library code and a
user's own scripts compose the same files with :func:`experiment_config`, from any working directory and
from an installed wheel alike:

    >>> cfg = experiment_config("hopper", "medium", seed=1, overrides=["algo=es_wp"])
    >>> cfg.env.name, cfg.data.level, cfg.seed, cfg.algo.name
    ('hopper', 'medium', 1, 'es_wp')
    >>> (CONFIG_DIR / "algo" / "bies.yaml").is_file()
    True
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig

__all__ = ["CONFIG_DIR", "experiment_config"]

#: the folder of ``config.yaml`` and its groups (``env``, ``data``, ``algo``, ``model``, ``logger``, …)
CONFIG_DIR = Path(__file__).resolve().parent / "conf"


def experiment_config(env: str, level: str, seed: int = 0, overrides: Sequence[str] = (),
                      config_name: str = "config") -> DictConfig:
    """The config ``python examples/bies.py env=<env> data=<level> seed=<seed> <overrides…>`` runs with.

    ``overrides`` are Hydra's command-line overrides (``"algo=es_wp"``, ``"data.num_steps=20000"``,
    ``"+experiment=quick"``). The Hydra-only ``hydra`` node is left out. Inside a running Hydra app (whose
    global state Hydra lets only one user hold), pass that app's own ``cfg`` to the builders instead.

    Raises:
        RuntimeError: called inside a running Hydra app.
    """
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        raise RuntimeError("experiment_config() cannot compose inside a running Hydra app: pass the app's cfg "
                           "to torchrl_bies.data.make_offline_data and torchrl_bies.builders.make_experiment_env "
                           "instead")
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=config_name, overrides=[f"env={env}", f"data={level}", f"seed={seed}",
                                                           *overrides])
