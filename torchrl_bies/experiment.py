"""The S-MDP an experiment's run searches in, in one call: ``make_smdp_env("hopper", "medium", seed=k)``.

It wires the layers below from the package's own configs (:func:`torchrl_bies.config.experiment_config`):
the dataset (generated or loaded), the ensemble of run seed ``k`` from the cache or a model store
(:func:`torchrl_bies.data.root.model_stores`), and the env (:func:`torchrl_bies.envs.make_smdp_env`)
seeded as the run's. It sits above :mod:`torchrl_bies.builders` and :mod:`torchrl_bies.envs`, which
import neither it nor each other in a circle (``tests/test_layers.py``). ``torchrl_bies.make_smdp_env``
is this function; with a model and a dataset instead of names it is :func:`torchrl_bies.envs.make_smdp_env`.

Example:
    >>> from torchrl_bies import make_smdp_env
    >>> make_smdp_env("hopper", 3)
    Traceback (most recent call last):
    TypeError: make_smdp_env('hopper', ...): the second argument is then a dataset level (a str, e.g. 'medium'), got int
    >>> env = make_smdp_env("hopper", "medium", seed=0, batch_size=[64])  # doctest: +SKIP
    >>> # the main job's S-MDP: loaded from artifacts/smdp, or trained for 20-65 minutes
"""
from __future__ import annotations

from collections.abc import Sequence

from torchrl_bies.builders import make_experiment_env
from torchrl_bies.config import experiment_config
from torchrl_bies.data.from_config import make_offline_data
from torchrl_bies.data.offline import OfflineData
from torchrl_bies.envs.factory import make_smdp_env as make_env_on
from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.models.cache import check_train_choice
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.validation import validate_run_config

__all__ = ["make_smdp_env"]


def make_smdp_env(model: GaussianEnsemble | str, data: OfflineData | str, *, seed: int | None = None,
                  overrides: Sequence[str] = (), train: str = "auto", progress: bool = True,
                  device: str = "cpu", **env_kwargs) -> SMDPEnv:
    """``make_smdp_env("hopper", "medium", seed=k)`` is the S-MDP that ``python examples/bies.py env=hopper
    data=medium seed=k`` searches in, its config composed with Hydra ``overrides`` (such as
    ``["data.num_steps=20000", "model=tiny"]``) and checked before any work. ``seed`` is the *run* seed
    (default 0); the env's next-state sampling and disagreement are the config's ``model.*``. A missing
    S-MDP is trained with a :class:`~torchrl_bies.models.cache.SMDPTrainingWarning` first (20–65 minutes
    on one CPU thread); ``train="never"`` raises :class:`~torchrl_bies.models.cache.SMDPNotTrainedError`
    instead. ``env_kwargs`` go to :func:`torchrl_bies.envs.make_smdp_env` (``batch_size``, ``max_steps``,
    ``penalty``, ``init_states``).

    With a :class:`~torchrl_bies.models.GaussianEnsemble` and its :class:`~torchrl_bies.data.OfflineData`
    instead of names, this is :func:`torchrl_bies.envs.make_smdp_env` (``overrides``, ``train`` and
    ``progress`` then have no use).
    """
    if not isinstance(model, str):
        return make_env_on(model, data, seed=seed, device=device, **env_kwargs)
    check_train_choice(train)
    if not isinstance(data, str):
        raise TypeError(f"make_smdp_env({model!r}, ...): the second argument is then a dataset level (a str, e.g. "
                        f"'medium'), got {type(data).__name__}")
    cfg = experiment_config(model, data, 0 if seed is None else seed, overrides)
    validate_run_config(cfg)
    offline = make_offline_data(cfg.env.name, cfg.data, progress=progress)
    return make_experiment_env(cfg, offline, device, progress=progress, train=train, **env_kwargs)[0]
