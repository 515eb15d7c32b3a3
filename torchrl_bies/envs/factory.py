"""``make_smdp_env``: an :class:`SMDPEnv` for a dataset and its trained ensemble, or, in one call, the S-MDP
the experiments' run of a task searches in.

Example:
    >>> env = make_smdp_env(model, data, batch_size=[64])  # doctest: +SKIP
    >>> env = make_smdp_env("hopper", "medium", seed=0, batch_size=[64])  # the main job's; doctest: +SKIP
"""
from __future__ import annotations

from collections.abc import Sequence

from torchrl_bies.data.offline import OfflineData
from torchrl_bies.tasks import EPISODE_STEPS, action_bounds
from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import get_termination_fn

__all__ = ["make_smdp_env"]


def make_smdp_env(model: GaussianEnsemble | str, data: OfflineData | str, *, batch_size=None, device="cpu",
                  next_state: str = "sample", penalty: bool = True, seed: int | None = None,
                  init_states=None, uncertainty_members: str = "all", max_steps: int | None = EPISODE_STEPS,
                  train: str = "auto", overrides: Sequence[str] = (), progress: bool = True) -> SMDPEnv:
    """The S-MDP of ``data``'s task: the task's termination and action bounds, start states from the dataset,
    and the task's time limit.

    **One call** (``model`` an env name, ``data`` a level): ``make_smdp_env("hopper", "medium", seed=k)`` is
    the S-MDP that ``python examples/bies.py env=hopper data=medium seed=k`` searches in, built from the
    package's own configs (:func:`torchrl_bies.config.experiment_config`, with Hydra ``overrides`` such as
    ``["data.num_steps=20000", "model=tiny"]``): the dataset (generated or loaded), the ensemble of run seed
    ``k`` from the cache or a model store (``artifacts/smdp``), and the env's noise seeded as the run's.
    ``seed`` is then the *run* seed (default 0), ``next_state`` and ``uncertainty_members`` the config's
    ``model.*``. A missing S-MDP is trained with a warning first (40–130 minutes on one CPU thread);
    ``train="never"`` raises :class:`~torchrl_bies.models.cache.SMDPNotTrainedError` instead.

    ``init_states`` defaults to ρ₀ (the dataset's episode starts); MOPO-style branched rollouts pass every
    dataset state instead (``data.data["observation"]``). ``max_steps`` defaults to the tasks' episode
    length (1000, Gymnasium's ``TimeLimit`` for the MuJoCo v5 tasks), so a collector's episodes end as they
    do in the real env; ``None`` never truncates. It writes ``"step_count"``: do not add TorchRL's
    ``StepCounter`` on top (pass ``max_steps`` instead).
    """
    if isinstance(model, str):
        return _experiment_env(model, data, seed=0 if seed is None else seed, overrides=overrides, train=train,
                               progress=progress, batch_size=batch_size, device=device, penalty=penalty,
                               init_states=init_states, max_steps=max_steps)
    low, high = action_bounds(data.env)
    init = data.stats.init_states if init_states is None else init_states
    return SMDPEnv(model.to(device), init, get_termination_fn(data.env), low, high,
                   next_state=next_state, penalty=penalty, device=device, batch_size=batch_size, seed=seed,
                   uncertainty_members=uncertainty_members, max_steps=max_steps)


def _experiment_env(env: str, level: str, seed: int, overrides: Sequence[str], train: str, progress: bool,
                    device: str, **env_kwargs) -> SMDPEnv:
    """:func:`make_smdp_env`'s one call: the package's config of the task, checked before any work."""
    from torchrl_bies.builders import make_experiment_env, make_offline_data
    from torchrl_bies.config import experiment_config
    from torchrl_bies.models.cache import check_train_choice
    from torchrl_bies.validation import validate_run_config

    check_train_choice(train)
    if not isinstance(level, str):
        raise TypeError(f"make_smdp_env({env!r}, ...): the second argument is then a dataset level (a str, e.g. "
                        f"'medium'), got {type(level).__name__}")
    cfg = experiment_config(env, level, seed, overrides)
    validate_run_config(cfg)
    data = make_offline_data(cfg.env.name, cfg.data, progress=progress)
    return make_experiment_env(cfg, data, device, progress=progress, train=train, **env_kwargs)[0]
