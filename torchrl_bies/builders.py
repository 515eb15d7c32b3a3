"""Factories from Hydra config slices to objects (``make_*(cfg.<group>, ...)``): the S-MDP model and env, the
policy and its behaviour cloning, the evaluator. Each takes only its slice of the config and never mutates it.

Elsewhere: the data's (:mod:`torchrl_bies.data.from_config`), the search's (:mod:`torchrl_bies.es.from_config`),
the logger's (:mod:`torchrl_bies.loggers`), a run's identity (:mod:`torchrl_bies.run_identity`) and a script's
first steps (:func:`torchrl_bies.refusals.start_run`).
"""
from __future__ import annotations

import dataclasses

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_bies.data import OfflineData
from torchrl_bies.models import EnsembleConfig, GaussianEnsemble, TrainConfig, fit_or_load_ensemble
from torchrl_bies.models.trainer import holdout_unit

__all__ = ["ensemble_configs", "make_smdp_model", "make_experiment_env", "make_policy", "make_bc_config",
           "make_initial_policy", "make_evaluator"]


def ensemble_configs(cfg: DictConfig, seed: int, source: str = "generated") -> tuple[EnsembleConfig, TrainConfig]:
    """``(EnsembleConfig, TrainConfig)`` from ``cfg.model``; the training seed is the run's seed and
    ``holdout_unit: auto`` is resolved for the data ``source``."""
    ens = OmegaConf.to_container(cfg.ensemble, resolve=True)
    train = OmegaConf.to_container(cfg.train, resolve=True)
    train["holdout_unit"] = holdout_unit(train.get("holdout_unit", "rows"), source)
    return EnsembleConfig(**ens), TrainConfig(**train, seed=seed)


def make_smdp_model(cfg: DictConfig, data: OfflineData, seed: int, device: str = "cpu",
                    progress: bool = True, train: str = "auto") -> tuple[GaussianEnsemble, dict]:
    """The S-MDP ensemble of ``data`` from ``cfg`` (a ``model`` config): loaded from the cache or a model store,
    else trained (``train="auto"``, announced by a warning) or refused (``train="never"``); a training also saves
    the shorter budgets ``cfg.snapshots`` names (:func:`~torchrl_bies.models.cache.fit_or_load_ensemble`)."""
    model_cfg, train_cfg = ensemble_configs(cfg, seed, data.source)
    return fit_or_load_ensemble(data, train_cfg, model_cfg, device=device, progress=progress, cache=cfg.cache,
                                train=train, snapshots=list(cfg.get("snapshots") or ()))


def make_experiment_env(cfg: DictConfig, data: OfflineData, device: str = "cpu", progress: bool = True,
                        train: str = "auto", **env_kwargs):
    """The S-MDP env a run of ``cfg`` (a whole run config: ``cfg.model``, ``cfg.seed``) searches in, on
    ``data``: the model of run seed ``cfg.seed``'s model seed, the env's noise seeded with its S-MDP seed, and
    ``cfg.model``'s next-state and disagreement options. ``env_kwargs`` go to
    :func:`~torchrl_bies.envs.make_smdp_env` (``batch_size``, ``max_steps``, ``penalty``, ``init_states``).

    Returns ``(env, info)``, ``info`` the S-MDP's training report (``cache_hit``, ``holdout_mse``, …).
    """
    from torchrl_bies.envs.factory import make_smdp_env
    from torchrl_bies.seeding import run_seeds

    seeds = run_seeds(cfg.seed)
    model, info = make_smdp_model(cfg.model, data, seeds.model, device, progress=progress, train=train)
    env = make_smdp_env(model, data, device=device, next_state=cfg.model.next_state, seed=seeds.smdp,
                        uncertainty_members=cfg.model.uncertainty_members, **env_kwargs)
    return env, info


def make_policy(cfg: DictConfig, data: OfflineData):
    """The BiES MLP policy of ``cfg.algo.policy``, normalised with the dataset's state statistics."""
    from torchrl_bies.tasks import action_bounds
    from torchrl_bies.policies import MLPPolicy

    low, high = action_bounds(data.env)
    return MLPPolicy(data.data["observation"].shape[-1], data.data["action"].shape[-1], hidden=tuple(cfg.hidden),
                     low=torch.tensor(low), high=torch.tensor(high), activation=cfg.activation,
                     obs_mean=data.stats.obs_mean, obs_var=data.stats.obs_var)


def make_bc_config(cfg: DictConfig, seed: int):
    """The :class:`~torchrl_bies.policies.BCConfig` of ``cfg.algo.bc`` (``enabled`` is the caller's switch)."""
    from torchrl_bies.policies import BCConfig

    fields = {f.name for f in dataclasses.fields(BCConfig)} - {"seed"}
    return BCConfig(**{k: cfg[k] for k in fields}, seed=seed)


def make_initial_policy(cfg: DictConfig, data: OfflineData, seeds, device: str = "cpu", progress: bool = True,
                        fit: bool = True):
    """θ₀ of a run from ``cfg.algo``: the policy of ``cfg.policy``, initialised from ``seeds.policy`` and
    behaviour-cloned (``cfg.bc``, ``seeds.bc``) unless ``cfg.bc.enabled`` is false or ``fit`` is (a resumed
    run loads its θ). The same seeds give the run's clone, so ``scripts/probe_clone.py`` rebuilds it exactly.

    Args:
        cfg: the ``algo`` config.
        data: the dataset (its state statistics normalise the policy; BC fits its rows).
        seeds: the run's :func:`~torchrl_bies.seeding.run_seeds`.
        device: where the policy lives and BC runs.
        progress: show BC's bar.
        fit: run BC (when ``cfg.bc.enabled``).

    Returns ``(policy, bc_report)``, the report ``None`` without BC.

    Example:
        >>> policy, report = make_initial_policy(cfg.algo, data, run_seeds(0))  # doctest: +SKIP
    """
    from torchrl_bies.policies import behavior_cloning

    torch.manual_seed(seeds.policy)  # theta_0 must not depend on what ran before (e.g. a cached S-MDP or not)
    policy = make_policy(cfg.policy, data).to(device)
    report = None
    if cfg.bc.enabled and fit:
        report = behavior_cloning(policy, data, make_bc_config(cfg.bc, seeds.bc), device=device, progress=progress)
    return policy, report


def make_evaluator(cfg: DictConfig, env: str, seed: int, ref_scores=None, progress: bool = False):
    """``policy -> scores`` in the real env from ``cfg.algo.eval``: ``episodes`` episodes reset with seeds
    ``seed, seed + 1, …`` (the run's ``run_seeds(k).eval``)."""
    from torchrl_bies.evaluation.real_env import evaluate_policy

    def evaluate(policy):
        return evaluate_policy(env, policy, episodes=cfg.episodes, seed=seed, ref_scores=ref_scores,
                               progress=progress)
    return evaluate

