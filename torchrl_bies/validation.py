"""Every config value checked when a run starts, before any data, model or search work.

A bad value stops the run with one line that names the key, the value and the valid range
(``algo.sigma=0.0: must be in [1e-06, 1000] …``), instead of an error deep in torch, NumPy or comocma,
possibly after a 40-minute S-MDP training.

Example:
    >>> from omegaconf import OmegaConf
    >>> validate_run_config(OmegaConf.create({"seed": 0, "algo": {"sigma": 0.0}}))  # doctest: +IGNORE_EXCEPTION_DETAIL
    Traceback (most recent call last):
    ConfigError: algo.sigma=0.0: must be in [1e-06, 1000] (θ is float32: a smaller σ leaves every candidate equal to θ)
"""
from __future__ import annotations

import math
from typing import Callable

from omegaconf import DictConfig, ListConfig, OmegaConf

__all__ = ["ConfigError", "validate_run_config", "RULES"]


class ConfigError(ValueError):
    """A config value outside its valid range."""


def _int(x) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _num(x) -> bool:
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) and math.isfinite(x)


def _positive_int(x) -> bool:
    return _int(x) and x > 0


def _nonneg_int(x) -> bool:
    return _int(x) and x >= 0


def _positive(x) -> bool:
    return _num(x) and x > 0


def _nonneg(x) -> bool:
    return _num(x) and x >= 0


def _within(lo: float, hi: float, open_lo: bool = False) -> Callable:
    """A number in ``[lo, hi]`` (``(lo, hi]`` with ``open_lo``)."""
    return lambda x: _num(x) and (x > lo if open_lo else x >= lo) and x <= hi


def _one_of(*choices) -> tuple[Callable, str]:
    return (lambda x: x in choices), "must be one of " + ", ".join(map(str, choices))


def _bool(x) -> bool:
    return isinstance(x, bool)


def _sizes(x) -> bool:
    return isinstance(x, list) and len(x) > 0 and all(_positive_int(v) for v in x)


#: the largest step, perturbation and penalty a float32 θ and float32 returns carry without overflowing:
#: ``algo.lr=1e300`` is inf in float32 (θ non-finite at iteration 1), ``sigma=1e-30`` leaves every candidate
#: equal to θ (float32 resolves about 1e-7·|θ|), ``penalty_lambda=1e300`` makes every J_pen -inf
MAX_STEP, MIN_SIGMA, MAX_PENALTY = 1e3, 1e-6, 1e6


#: ``key -> (check, what a valid value is)``; a key absent from a config is not checked
RULES: dict[str, tuple[Callable, str]] = {
    "seed": (_nonneg_int, "must be a non-negative integer"),
    "threads": (lambda x: x == "auto" or _positive_int(x), "must be 'auto' or a positive integer"),
    "parallel": _one_of("blocks", "intra_op"),
    "data.num_steps": (_positive_int, "must be a positive integer"),
    "data.seed": (_nonneg_int, "must be a non-negative integer"),
    "algo.iterations": (_nonneg_int, "must be a non-negative integer"),
    "algo.num_pairs": (_positive_int, "must be a positive integer"),
    "algo.num_elites": (_positive_int, "must be a positive integer ≤ algo.num_pairs"),
    "algo.sigma": (_within(MIN_SIGMA, MAX_STEP), f"must be in [{MIN_SIGMA:g}, {MAX_STEP:g}] (θ is float32: a "
                                                  f"smaller σ leaves every candidate equal to θ)"),
    "algo.lr": (_within(0, MAX_STEP, open_lo=True), f"must be in (0, {MAX_STEP:g}]"),
    "algo.alpha": (lambda x: x is None or (_num(x) and 0 <= x <= 1), "must be null (the weighting's own) or in [0, 1]"),
    "algo.penalty_lambda": (_within(0, MAX_PENALTY), f"must be in [0, {MAX_PENALTY:g}] (larger overflows J_pen "
                                                     f"in float32)"),
    "algo.optimizer": (lambda x: x in ("adam", "sgd"), "must be one of adam, sgd"),
    "algo.grad_normalization": (lambda x: x in ("none", "ars", "ars_initial", "ars_ema", "l2"),
                                "must be one of none, ars, ars_initial, ars_ema, l2"),
    "algo.weighting": (lambda x: x in ("mgda", "constrained", "constrained_median", "cagrad"),
                       "must be one of mgda, constrained, constrained_median, cagrad"),
    "algo.objective": (lambda x: x in ("bi", "penalized", "lcb"), "must be one of bi, penalized, lcb"),
    "algo.q_average": (lambda x: x in ("horizon", "alive"), "must be one of horizon, alive"),
    "algo.crn": (lambda x: x in ("none", "pairs", "population"), "must be one of none, pairs, population"),
    "algo.scale_ema": (lambda x: _num(x) and 0 < x <= 1, "must be in (0, 1]"),
    "algo.lr_decay": (lambda x: _num(x) and 0 < x <= 1, "must be in (0, 1]"),
    "algo.sigma_decay": (lambda x: _num(x) and 0 < x <= 1, "must be in (0, 1]"),
    "algo.constraint_delta": (_nonneg, "must be ≥ 0"),
    "algo.dual_lr": (_nonneg, "must be ≥ 0"),
    "algo.multiplier_init": (_nonneg, "must be ≥ 0"),
    "algo.cagrad_c": (_nonneg, "must be ≥ 0"),
    "algo.lcb_k": (lambda x: x is None or _nonneg(x), "must be null or ≥ 0"),
    "algo.diag_starts": (lambda x: x is None or _positive_int(x), "must be null or a positive integer"),
    "algo.horizon": (_positive_int, "must be a positive integer"),
    "algo.num_starts": (_positive_int, "must be a positive integer"),
    "algo.cloud_every": (_positive_int, "must be a positive integer"),
    "algo.eval.every": (_positive_int, "must be a positive integer"),
    "algo.eval.episodes": (_positive_int, "must be a positive integer"),
    "algo.bc.steps": (_nonneg_int, "must be a non-negative integer"),
    "algo.bc.batch_size": (_positive_int, "must be a positive integer"),
    "algo.bc.lr": (_within(0, 1, open_lo=True), "must be in (0, 1]"),
    "algo.como.num_kernels": (_positive_int, "must be a positive integer"),
    "algo.como.sigma0": (_positive, "must be > 0"),
    "algo.como.popsize": (lambda x: x is None or (_int(x) and x >= 2), "must be null or an integer ≥ 2"),
    "algo.como.reference_margin": (_nonneg, "must be ≥ 0"),
    "model.train.lr": (_within(0, 1, open_lo=True), "must be in (0, 1] (Adam diverges far below 1)"),
    "model.train.batch_size": (_positive_int, "must be a positive integer"),
    "model.train.holdout_ratio": (lambda x: _num(x) and 0 < x < 1, "must be in (0, 1)"),
    "model.train.holdout_unit": (lambda x: x in ("auto", "rows", "episodes"), "must be one of auto, rows, episodes"),
    "model.train.max_epochs": (lambda x: x is None or _positive_int(x), "must be null or a positive integer"),
    "model.train.max_gradient_steps": (lambda x: x is None or _positive_int(x), "must be null or a positive integer"),
    "model.train.max_time_s": (lambda x: x is None or _positive(x), "must be null or > 0"),
    "model.ensemble.num_members": (lambda x: _int(x) and x >= 2, "must be an integer ≥ 2 (q needs two members)"),
    "model.ensemble.num_elites": (_positive_int, "must be a positive integer ≤ model.ensemble.num_members"),
    # choices: the same lists as the modules that read them (tests/reliability/test_bad_config.py keeps them equal)
    "env.name": _one_of("hopper", "halfcheetah", "walker2d"),
    "data.level": _one_of("random", "medium", "medium-replay", "expert", "medium-expert", "mixed"),
    "data.source": _one_of("generated", "minari", "d4rl"),
    "data.nonfinite": _one_of("raise", "drop"),
    "data.actions_out_of_bounds": _one_of("warn", "clip", "raise"),
    "model.next_state": _one_of("sample", "mean"),
    "model.uncertainty_members": _one_of("all", "elites"),
    "model.cache": (_bool, "must be true or false"),
    "model.snapshots": (lambda x: isinstance(x, list) and all(_positive_int(b) for b in x),
                        "must be a list of positive integers (gradient-step budgets)"),
    "model.train.bootstrap": _one_of("bootstrap", "permutation"),
    "model.train.lr_schedule": _one_of("constant", "cosine"),
    "model.train.lr_min": (_nonneg, "must be ≥ 0"),
    "model.train.fused_adam": (_bool, "must be true or false"),
    "model.train.step": _one_of("autograd", "fused"),
    "model.train.matmul_dtype": _one_of("float32", "bfloat16"),
    "model.train.max_holdout": (_positive_int, "must be a positive integer"),
    "model.train.patience": (_positive_int, "must be a positive integer"),
    "model.train.improvement": (lambda x: _num(x) and 0 <= x < 1, "must be in [0, 1)"),
    "model.ensemble.hidden": (_sizes, "must be a non-empty list of positive integers"),
    "model.ensemble.weight_decay": (lambda x: isinstance(x, list) and all(_nonneg(v) for v in x),
                                    "must be a list of numbers ≥ 0, one per layer"),
    "model.ensemble.init_max_logvar": (_num, "must be a finite number"),
    "model.ensemble.init_min_logvar": (_num, "must be a finite number"),
    "model.ensemble.logvar_bound_coef": (_nonneg, "must be ≥ 0"),
    "algo.searcher": _one_of("bies", "como_cma_es", "bc"),
    "algo.rollout": _one_of("fused", "env"),
    "algo.compile": (_bool, "must be true or false"),
    "algo.policy.hidden": (_sizes, "must be a non-empty list of positive integers"),
    "algo.policy.activation": _one_of("tanh", "relu", "silu"),
    "algo.bc.enabled": (_bool, "must be true or false"),
    "algo.bc.holdout": (_nonneg_int, "must be a non-negative integer"),
    "algo.como.diagonal": (_bool, "must be true or false"),
    "algo.como.select": _one_of("knee", "max_return", "max_certainty"),
    "logger.backend": _one_of("csv", "wandb", "tensorboard"),
    "logger.mode": (lambda x: x is None or x in ("online", "offline", "disabled"),
                    "must be null ($WANDB_MODE, else offline), online, offline or disabled"),
    "device": (lambda x: isinstance(x, str) and (x == "cpu" or x == "cuda" or (x.startswith("cuda:") and
                                                                            x[5:].isdigit())),
               "must be cpu, cuda or cuda:<index>"),
    "progress": (_bool, "must be true or false"),
    "resume": (_bool, "must be true or false"),
    "mopo.horizon": (lambda x: x is None or _positive_int(x), "must be null or a positive integer"),
    "mopo.penalty": (lambda x: x is None or _within(0, MAX_PENALTY)(x), f"must be null or in [0, {MAX_PENALTY:g}]"),
    "mopo.epochs": (_positive_int, "must be a positive integer"),
    "mopo.steps_per_epoch": (_positive_int, "must be a positive integer"),
    "mopo.rollout_every": (_positive_int, "must be a positive integer"),
    "mopo.rollout_batch": (_positive_int, "must be a positive integer"),
    "mopo.model_buffer": (_positive_int, "must be a positive integer"),
    "mopo.real_ratio": (lambda x: _num(x) and 0 <= x <= 1, "must be in [0, 1]"),
    "mopo.batch_size": (_positive_int, "must be a positive integer"),
    "mopo.lr": (_within(0, 1, open_lo=True), "must be in (0, 1]"),
    "mopo.gamma": (lambda x: _num(x) and 0 <= x < 1, "must be in [0, 1)"),
    "mopo.tau": (_within(0, 1, open_lo=True), "must be in (0, 1]"),
    "mopo.hidden": (_sizes, "must be a non-empty list of positive integers"),
    "mopo.eval_every": (_positive_int, "must be a positive integer"),
    "mopo.eval_episodes": (_positive_int, "must be a positive integer"),
    "probe.k": (_positive_int, "must be a positive integer"),
    "probe.steps": (lambda x: isinstance(x, list) and len(x) > 0 and all(_nonneg_int(v) for v in x),
                    "must be a non-empty list of non-negative integers"),
}


def _get(cfg: DictConfig, key: str):
    node = cfg
    for part in key.split("."):
        if not isinstance(node, DictConfig) or part not in node:
            return _MISSING
        node = node[part]
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, (DictConfig, ListConfig)) else node


_MISSING = object()


def validate_run_config(cfg: DictConfig) -> None:
    """Raises :class:`ConfigError` on the first value outside its range (see :data:`RULES`)."""
    for key, (check, valid) in RULES.items():
        value = _get(cfg, key)
        if value is not _MISSING and not check(value):
            raise ConfigError(f"{key}={value!r}: {valid}")
    objective, lcb_k = _get(cfg, "algo.objective"), _get(cfg, "algo.lcb_k")
    if objective is not _MISSING and lcb_k is not _MISSING and (objective == "lcb") != (lcb_k is not None):
        raise ConfigError(f"algo.objective={objective!r}, algo.lcb_k={lcb_k!r}: objective=lcb needs a number "
                          f"lcb_k, and lcb_k is read only with objective=lcb")
    if _get(cfg, "algo.rollout") == "env" and (_get(cfg, "algo.crn") not in (_MISSING, "none") or lcb_k not in
                                               (_MISSING, None) or _get(cfg, "algo.diag_starts") not in (_MISSING, None)):
        raise ConfigError("algo.rollout=env: algo.crn, algo.lcb_k and algo.diag_starts need algo.rollout=fused")
    pairs, elites = _get(cfg, "algo.num_pairs"), _get(cfg, "algo.num_elites")
    if pairs is not _MISSING and elites is not _MISSING and elites > pairs:
        raise ConfigError(f"algo.num_elites={elites!r}: must be ≤ algo.num_pairs={pairs}")
    members, elites = _get(cfg, "model.ensemble.num_members"), _get(cfg, "model.ensemble.num_elites")
    if members is not _MISSING and elites is not _MISSING and elites > members:
        raise ConfigError(f"model.ensemble.num_elites={elites!r}: must be ≤ model.ensemble.num_members={members}")
    hidden, decay = _get(cfg, "model.ensemble.hidden"), _get(cfg, "model.ensemble.weight_decay")
    if hidden is not _MISSING and decay is not _MISSING and len(decay) != len(hidden) + 1:
        raise ConfigError(f"model.ensemble.weight_decay={decay!r}: needs one entry per layer ({len(hidden) + 1} for "
                          f"model.ensemble.hidden={hidden!r})")
    snapshots, budget = _get(cfg, "model.snapshots"), _get(cfg, "model.train.max_gradient_steps")
    if snapshots not in (_MISSING, None, []):
        if budget in (_MISSING, None) or any(b >= budget for b in snapshots):
            raise ConfigError(f"model.snapshots={snapshots!r}: each budget must be below model.train.max_gradient_steps"
                              f"={None if budget is _MISSING else budget}")
        if _get(cfg, "model.train.lr_schedule") not in (_MISSING, "constant") or \
                _get(cfg, "model.train.max_time_s") not in (_MISSING, None) or _get(cfg, "model.cache") is False:
            raise ConfigError(f"model.snapshots={snapshots!r}: needs model.train.lr_schedule=constant, no "
                              f"model.train.max_time_s and model.cache=true")
    dtype = _get(cfg, "model.train.matmul_dtype")
    if dtype not in (_MISSING, "float32") and _get(cfg, "model.train.step") != "fused":
        raise ConfigError(f"model.train.matmul_dtype={dtype}: needs model.train.step=fused (the autograd step runs "
                          f"in float32)")
    device = _get(cfg, "device")
    if isinstance(device, str) and device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"device={device}: torch sees no CUDA device on this machine: use device=cpu")
        if ":" in device and int(device[5:]) >= torch.cuda.device_count():
            raise ConfigError(f"device={device}: this machine has {torch.cuda.device_count()} CUDA device(s)")
    path, source = _get(cfg, "data.path"), _get(cfg, "data.source")
    if path not in (_MISSING, None) and source != "d4rl":
        raise ConfigError(f"data.path={path!r} is read only with data.source=d4rl (got data.source={source!r})")
