"""Factories from Hydra config slices to objects (``make_*(cfg.<group>, ...)``).

Each takes only its slice of the config and never mutates it.

Example:
    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"level": "random", "source": "generated", "dataset_id": None, "path": None,
    ...                         "num_steps": 1000, "seed": 0, "nonfinite": "raise"})
    >>> data = make_offline_data("hopper", cfg, progress=False)  # doctest: +SKIP
"""
from __future__ import annotations

import dataclasses

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_bies.data import OfflineData, OfflineDataError, load_offline_data
from torchrl_bies.models import EnsembleConfig, GaussianEnsemble, TrainConfig, fit_or_load_ensemble
from torchrl_bies.models.trainer import omit_original_values
from torchrl_bies.tasks import COMPOSITE_LEVELS

__all__ = ["make_offline_data", "composite_parts", "make_smdp_model", "ensemble_configs", "make_policy", "make_initial_policy", "make_bc_config", "make_evaluator", "method_name", "make_searcher", "make_problem",
           "make_logger", "restart_logger_files", "RESTARTED_LOGGERS", "logger_callback", "wandb_run_id",
           "replay_history", "log_config", "summary_scalars", "SUMMARY_SKIPPED", "write_summary", "log_summary",
           "run_config_key", "run_hparams", "search_iterations", "run_tag", "register_resolvers", "RESUMABLE_CHANGES",
           "start_run", "group_config_key", "GROUP_IGNORED"]


def start_run(cfg: DictConfig):
    """A run script's first steps, in order: the config checked
    (:func:`~torchrl_bies.validation.validate_run_config`; a bad value ends the process with one line,
    ``error: …``, before any work), torch's threads set (:func:`~torchrl_bies.runtime.configure_threads` with
    ``cfg.threads`` and the jobs running beside it, before any torch work: no oversubscription), denormals
    flushed (trained ensembles hold them: ~1.5x slower without), and every random stream of ``cfg.seed``
    derived (:func:`~torchrl_bies.seeding.run_seeds`), torch's global one seeded with its ``run`` seed.
    Returns ``(threads, seeds)``.

    >>> from torchrl_bies.config import experiment_config
    >>> threads, seeds = start_run(experiment_config("hopper", "medium", seed=3, overrides=["threads=1"]))
    >>> threads, seeds.run, torch.initial_seed()
    (1, 3, 3)
    >>> _ = torch.set_flush_denormal(False)  # (this doctest's process as it was)
    """
    from torchrl_bies.runtime import configure_threads, flush_denormals, launcher_jobs
    from torchrl_bies.seeding import run_seeds
    from torchrl_bies.validation import ConfigError, validate_run_config

    try:
        validate_run_config(cfg)
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    threads = configure_threads(cfg.threads, launcher_jobs())
    flush_denormals()
    seeds = run_seeds(cfg.seed)
    torch.manual_seed(seeds.run)
    return threads, seeds


def make_offline_data(env: str, cfg: DictConfig, progress: bool = True, batch_size: int = 256) -> OfflineData:
    """The offline dataset of ``cfg.data`` for ``env``; ``batch_size`` is its buffer's ``sample()`` size."""
    return load_offline_data(env, cfg.level, cfg.source, dataset_id=cfg.dataset_id, path=cfg.path,
                             seed=cfg.seed, num_steps=cfg.num_steps, nonfinite=cfg.nonfinite,
                             actions=cfg.get("actions_out_of_bounds", "warn"), progress=progress,
                             batch_size=batch_size)


def composite_parts(env: str, cfg: DictConfig, data: OfflineData, progress: bool = True) -> dict[str, int]:
    """The parts of the level of ``cfg`` (a ``data`` config) and the rows each gives ``data``, in order: a
    generated composite (``medium-expert``, ``mixed``) is its parts' rows one after the other; anything else,
    an official D4RL/Minari dataset included, is one part.

    Each part is loaded with ``cfg``'s own options (so rows dropped as non-finite are dropped alike) and
    checked against ``data`` by its length and first state.

    Raises:
        OfflineDataError: ``data`` is not the concatenation of its parts.

    Example (generates the parts if they are not cached):
        >>> data = make_offline_data("hopper", cfg.data)  # doctest: +SKIP
        >>> composite_parts("hopper", cfg.data, data)  # cfg: examples/bies.py's, data=mixed  # doctest: +SKIP
        {'random': 1000000, 'medium': 1000000, 'expert': 1000000}
    """
    parts = COMPOSITE_LEVELS.get(cfg.level, ())
    if not parts or cfg.source != "generated":  # an official D4RL/Minari dataset records no parts
        return {cfg.level: len(data)}
    lengths, firsts = {}, []
    for part in parts:  # each part once, keeping its length and first state only
        rows = make_offline_data(env, OmegaConf.merge(cfg, {"level": part}), progress=progress).data
        lengths[part] = rows.shape[0]
        firsts.append(rows["observation"][0].clone())
        del rows
    offsets = torch.tensor([0, *lengths.values()]).cumsum(0)[:-1].tolist()
    if sum(lengths.values()) != len(data) or not all(
            torch.equal(data.data["observation"][o], f) for o, f in zip(offsets, firsts)):
        raise OfflineDataError(f"{data.dataset_id} ({len(data)} rows) is not the concatenation of its parts "
                               f"{lengths}, so its rows cannot be labelled by part")
    return lengths


def holdout_unit(setting: str, source: str) -> str:
    """``model.train.holdout_unit`` resolved: ``auto`` holds out random rows for ``generated`` data (its
    open-loop quality is scored on a dataset generated with another seed) and whole episodes for every
    other source (so that the held-out episodes are the unseen trajectories the quality report uses).

    >>> holdout_unit("auto", "generated"), holdout_unit("auto", "minari"), holdout_unit("rows", "d4rl")
    ('rows', 'episodes', 'rows')
    """
    if setting == "auto":
        return "rows" if source == "generated" else "episodes"
    return setting


def ensemble_configs(cfg: DictConfig, seed: int, source: str = "generated") -> tuple[EnsembleConfig, TrainConfig]:
    """``(EnsembleConfig, TrainConfig)`` from ``cfg.model``; the training seed is the run's seed and
    ``holdout_unit: auto`` is resolved for the data ``source``."""
    ens = OmegaConf.to_container(cfg.ensemble, resolve=True)
    train = OmegaConf.to_container(cfg.train, resolve=True)
    train["holdout_unit"] = holdout_unit(train.get("holdout_unit", "rows"), source)
    return EnsembleConfig(**ens), TrainConfig(**train, seed=seed)


#: config entries that may change between a run and its resumption
RESUMABLE_CHANGES = ("algo.iterations", "mopo.epochs", "progress", "resume", "device", "logger", "threads")


#: config choices the run directory already names (exact keys: ``algo.sigma`` still counts)
RUN_DIR_NAMED = ("env", "data", "algo", "seed")
#: overrides (and their sub-keys) that do not change a run's results
RUN_DIR_IGNORED = ("logger", "progress", "resume", "device", "threads", "algo.iterations", "mopo.epochs", "hydra")


def run_tag(override_dirname: str) -> str:
    """The run directory's suffix: empty for the defaults, else ``-`` and a hash of the overrides that
    change results (``RUN_DIR_NAMED``, ``RUN_DIR_IGNORED`` and its sub-keys excepted), so that ``model=tiny`` or
    ``+experiment=quick`` never land in (and get refused by) the default run's directory.

    Used as ``${run_tag:${hydra:job.override_dirname}}`` in ``hydra.run.dir``.

    >>> run_tag("env=hopper,seed=1,logger=wandb"), run_tag("algo.iterations=200,progress=false")
    ('', '')
    >>> run_tag("+experiment=quick,model=tiny") == run_tag("model=tiny,+experiment=quick") != ""
    True
    """
    import hashlib
    import re

    items = re.findall(r"((?:[^,\[\]]|\[[^\]]*\])+)", override_dirname or "")
    kept = []
    for item in items:
        key = item.split("=", 1)[0].lstrip("+~")
        if key not in RUN_DIR_NAMED and not any(key == k or key.startswith(k + ".") for k in RUN_DIR_IGNORED):
            kept.append(item)
    if not kept:
        return ""
    return "-" + hashlib.sha1(",".join(sorted(kept)).encode()).hexdigest()[:8]


def register_resolvers() -> None:
    """Registers the ``run_tag`` resolver the configs' ``hydra.run.dir`` uses (idempotent)."""
    if not OmegaConf.has_resolver("run_tag"):
        OmegaConf.register_new_resolver("run_tag", run_tag)


register_resolvers()


def run_config_key(cfg: DictConfig, ignore: tuple[str, ...] = RESUMABLE_CHANGES) -> str:
    """A hash of the resolved config without the entries ``ignore`` names (dotted keys; by default
    :data:`RESUMABLE_CHANGES`: a checkpoint only resumes its own run).

    ``model.train.holdout_unit`` does not enter when it resolves to ``rows`` for the data source, nor do the
    other training options at the value they had before they existed (a constant learning rate, ...:
    ``omit_original_values``), so the runs of that time still resume.
    """
    import hashlib
    import json

    c = OmegaConf.to_container(cfg, resolve=True)
    train = c.get("model", {}).get("train", {})
    if "holdout_unit" in train:
        source = c.get("data", {}).get("source", "generated")
        if holdout_unit(train["holdout_unit"], source) == "rows":
            train.pop("holdout_unit")
    if train:
        c["model"]["train"] = omit_original_values(train)
    for key in ignore:
        *parents, leaf = key.split(".")
        node = c
        for p in parents:
            node = node.get(p, {})
        node.pop(leaf, None)
    return hashlib.sha1(json.dumps(c, sort_keys=True, default=str).encode()).hexdigest()[:16]


#: config entries a run's group ignores (dotted keys): its seed (what a group's runs differ by), its task
#: (``env``, ``data.level``: the table's row, beside the dataset id) and the entries that change no result
GROUP_IGNORED = ("seed", "env", "data.level", "progress", "resume", "device", "logger", "threads", "model.cache")


def group_config_key(cfg) -> str:
    """The configuration a run's seed is one of: :func:`run_config_key` of ``cfg``
    without :data:`GROUP_IGNORED`, so the seeds of a method share it, on every task, and a quick preset or
    ``model=tiny`` does not.

    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"seed": 0, "env": {"name": "hopper"}, "data": {"level": "medium"},
    ...                         "model": {"ensemble": {"hidden": [200, 200]}}, "device": "cpu"})
    >>> other_seed_task = OmegaConf.merge(cfg, {"seed": 1, "env": {"name": "walker2d"}, "device": "cuda"})
    >>> tiny = OmegaConf.merge(cfg, {"model": {"ensemble": {"hidden": [64, 64]}}})
    >>> group_config_key(cfg) == group_config_key(other_seed_task) != group_config_key(tiny)
    True
    """
    return run_config_key(cfg, ignore=GROUP_IGNORED)


def run_hparams(cfg: DictConfig) -> dict:
    """The resolved config flattened to ``{"algo.sigma": 0.02, ...}`` with scalar values (lists and ``None``
    as strings), the form every TorchRL logger's ``log_hparams`` accepts (TensorBoard needs scalars).

    >>> run_hparams(OmegaConf.create({"seed": 0, "algo": {"sigma": 0.02, "alpha": None, "hidden": [64, 64]}}))
    {'seed': 0, 'algo.sigma': 0.02, 'algo.alpha': 'None', 'algo.hidden': '[64, 64]'}
    """
    def flat(node, prefix=""):
        for k, v in node.items():
            if isinstance(v, dict):
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v if isinstance(v, (int, float, str, bool)) else str(v)

    return dict(flat(OmegaConf.to_container(cfg, resolve=True)))


def make_smdp_model(cfg: DictConfig, data: OfflineData, seed: int, device: str = "cpu",
                    progress: bool = True, train: str = "auto") -> tuple[GaussianEnsemble, dict]:
    """The S-MDP ensemble of ``data`` from ``cfg`` (a ``model`` config): loaded from the cache or a model store,
    else trained (``train="auto"``, announced by a warning) or refused (``train="never"``)."""
    model_cfg, train_cfg = ensemble_configs(cfg, seed, data.source)
    return fit_or_load_ensemble(data, train_cfg, model_cfg, device=device, progress=progress, cache=cfg.cache,
                                train=train)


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


def method_name(cfg: DictConfig) -> str:
    """The name a run's results are grouped under: ``algo.name``, with ``_no_bc`` added when a swap of
    ``algo/bc=none`` turned behaviour cloning off in a method whose name does not say so.

    >>> method_name(OmegaConf.create({"name": "bies", "searcher": "bies", "bc": {"enabled": False}}))
    'bies_no_bc'
    >>> method_name(OmegaConf.create({"name": "bies_no_bc", "searcher": "bies", "bc": {"enabled": False}}))
    'bies_no_bc'
    """
    if cfg.bc.enabled or cfg.name.endswith("_no_bc") or cfg.searcher == "bc":
        return cfg.name
    return f"{cfg.name}_no_bc"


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


def make_policy(cfg: DictConfig, data: OfflineData):
    """The BiES MLP policy of ``cfg.algo.policy``, normalised with the dataset's state statistics."""
    from torchrl_bies.tasks import action_bounds
    from torchrl_bies.policies import MLPPolicy

    low, high = action_bounds(data.env)
    return MLPPolicy(data.data["observation"].shape[-1], data.data["action"].shape[-1], hidden=tuple(cfg.hidden),
                     low=torch.tensor(low), high=torch.tensor(high), activation=cfg.activation,
                     obs_mean=data.stats.obs_mean, obs_var=data.stats.obs_var)


#: ``algo.objective`` -> the evaluation entries BiES is told (bi: BiES; penalized: ES w/p, Eq. 2; lcb: BiES on the
#: members' lower confidence bound of J^r, ``algo.lcb_k``)
OBJECTIVES = {"bi": ("J_r", "J_q"), "penalized": ("J_pen",), "lcb": ("J_r_lcb", "J_q")}


def make_searcher(cfg: DictConfig, theta0, seed: int):
    """The searcher of ``cfg.algo``: BiES (and its ablations) or COMO-CMA-ES."""
    from torchrl_bies.es.core import BiES, BiESConfig

    if cfg.searcher == "como_cma_es":
        from torchrl_bies.es.como import ComoCMAES, ComoConfig

        return ComoCMAES(theta0, ComoConfig(**OmegaConf.to_container(cfg.como, resolve=True), seed=seed))
    if cfg.searcher not in ("bies", "bc"):  # bc: θ₀ itself, never asked (search_iterations is 0)
        raise ValueError(f"unknown searcher {cfg.searcher!r}; valid choices: bies, como_cma_es, bc")

    if cfg.objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {cfg.objective!r}; valid choices: {', '.join(OBJECTIVES)}")
    fields = {f.name for f in dataclasses.fields(BiESConfig)} - {"seed"}
    return BiES(theta0, BiESConfig(**{k: cfg[k] for k in fields}, seed=seed), objectives=OBJECTIVES[cfg.objective])


def search_iterations(cfg: DictConfig) -> int:
    """The ES iterations a run of ``cfg.algo`` makes: ``algo.iterations``, or 0 for ``searcher: bc``."""
    return 0 if cfg.searcher == "bc" else int(cfg.iterations)


def make_problem(cfg: DictConfig, env, policy, seed: int = 0):
    """The S-MDP evaluation problem of ``cfg.algo`` (``seed``: that of θ's fixed-draw diagnostics)."""
    from torchrl_bies.es.problem import SMDPProblem
    from torchrl_bies.policies import PolicyPopulation

    if (cfg.objective == "lcb") != (cfg.get("lcb_k") is not None):
        raise ValueError(f"algo.objective=lcb and algo.lcb_k go together (got objective={cfg.objective!r}, "
                         f"lcb_k={cfg.get('lcb_k')!r})")
    return SMDPProblem(env, PolicyPopulation(policy), horizon=cfg.horizon, num_starts=cfg.num_starts,
                       q_average=cfg.q_average, penalty_lambda=cfg.penalty_lambda, rollout=cfg.rollout,
                       compile=cfg.compile, crn=cfg.get("crn", "none"), lcb_k=cfg.get("lcb_k"),
                       diag_starts=cfg.get("diag_starts"), diag_seed=seed)


def logger_callback(logger):
    """``(metrics: dict, step: int) -> None`` writing one row of metrics to a TorchRL ``logger`` in one call
    (``log_metrics``: one W&B history row per iteration, not one per metric): the ``log`` of
    :class:`~torchrl_bies.trainers.ESLoop` and :class:`~torchrl_bies.trainers.MOPOTrainer`."""
    return lambda metrics, step: logger.log_metrics({k: float(v) for k, v in metrics.items()}, step=step)


def wandb_run_id(run_dir, config_key: str) -> str:
    """A W&B run id fixed by the run directory and the run's config key, so every process of one run (a
    resume, a rerun, more iterations) logs into the same W&B run (``resume="allow"``).

    >>> wandb_run_id("/runs/a", "k1") == wandb_run_id("/runs/a", "k1") != wandb_run_id("/runs/b", "k1")
    True
    """
    import hashlib
    from pathlib import Path

    return hashlib.sha256(f"{Path(run_dir).resolve()}|{config_key}".encode()).hexdigest()[:16]


#: loggers whose files start afresh every time a run starts (:func:`restart_logger_files`); a resumed run
#: replays its checkpoint's history into them
RESTARTED_LOGGERS = ("csv", "tensorboard")


def restart_logger_files(cfg: DictConfig, run_dir, exp_name: str) -> None:
    """Removes the files of the csv / TensorBoard logger of a run (under ``<run_dir>/<exp_name>``, which the
    two share: only this backend's) before its logger is made: ``resume=false`` starts them empty instead
    of appending to the old run's, and a resumed run writes them again from its checkpoint
    (:func:`replay_history`), so they hold each checkpointed iteration once, the last one too after a
    ``kill -9``, and nothing after it."""
    import shutil
    from pathlib import Path

    folder = Path(run_dir) / exp_name
    if cfg.backend == "csv":
        for name in ("scalars", "texts", "videos"):
            shutil.rmtree(folder / name, ignore_errors=True)
        for f in folder.glob("hparams*"):
            f.unlink()
    elif cfg.backend == "tensorboard":
        for f in folder.rglob("events.out.tfevents*"):
            f.unlink()


def replay_history(history: list[dict], log, step_key: str, extra: dict, backend: str) -> int:
    """A resumed run replays its ``history`` (metrics rows, ``row[step_key]`` the step) into ``log`` first,
    when its logger's files were restarted (:data:`RESTARTED_LOGGERS`) or it is now logged to another
    backend (``logger=wandb`` after a csv run), so the logger holds the whole curve, not only what is still
    to come; ``extra`` (kept in the run's checkpoint) records the backend. Returns the number of rows replayed.

    >>> logged, extra = [], {"logger": "csv"}
    >>> replay_history([{"epoch": 1, "loss": 0.5, "score": None}], lambda m, s: logged.append((s, m)), "epoch",
    ...                extra, "wandb"), logged, extra
    (1, [(1, {'epoch': 1, 'loss': 0.5})], {'logger': 'wandb'})
    >>> replay_history([{"epoch": 1, "loss": 0.5}], lambda m, s: logged.append((s, m)), "epoch", extra, "wandb")
    0
    """
    replayed = 0
    if backend in RESTARTED_LOGGERS or extra.get("logger") != backend:
        for row in history:
            log({k: v for k, v in row.items() if v is not None}, row[step_key])
            replayed += 1
    extra["logger"] = backend
    return replayed


def log_config(logger, hparams: dict) -> None:
    """The run's config (:func:`run_hparams`) into its ``logger`` as the run starts: W&B's config, the csv
    logger's ``hparams`` text. TensorBoard's hparams wait for the run's result and are written once with it
    (:func:`write_summary`), so its HParams tab shows each run's config beside its scores; a TensorBoard run
    that never finished has none."""
    from torchrl.record.loggers import TensorboardLogger

    if not isinstance(logger, TensorboardLogger):
        logger.log_hparams(hparams)


#: ``summary.json`` entries that name a run rather than measure it (its config holds them)
SUMMARY_SKIPPED = ("seed", "threads")


def summary_scalars(summary: dict, prefix: str = "summary/") -> dict[str, float]:
    """The numbers of a run's summary (``summary.json``) that a user charts, named for its logger: ``prefix``
    and the key, a nested dict's entries as ``key.entry``; finite ints and floats only (no flags, strings,
    ``None`` or NaN), :data:`SUMMARY_SKIPPED` left out.

    >>> summary_scalars({"seed": 0, "algo": "bies", "final_score": 71.5, "bc_score": None, "smdp_cache_hit": True,
    ...                  "alpha_mean": float("nan"), "deployed_uncertainty_stop": {"rule": "uncertainty_stop",
    ...                  "iteration": 10}})
    {'summary/final_score': 71.5, 'summary/deployed_uncertainty_stop.iteration': 10.0}
    """
    import math

    def flat(node, name=""):
        for k, v in node.items():
            if isinstance(v, dict):
                yield from flat(v, f"{name}{k}.")
            elif isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                yield f"{prefix}{name}{k}", float(v)

    return dict(flat({k: v for k, v in summary.items() if k not in SUMMARY_SKIPPED}))


def write_summary(logger, scalars: dict[str, float], step: int, hparams: dict) -> None:
    """Writes a run's summary ``scalars`` (:func:`summary_scalars`) to its TorchRL ``logger`` at ``step``:
    TensorBoard's as the metrics of its hparams (``add_hparams(hparams, scalars)`` into the run's own
    directory, not a timestamped sub-run: the HParams tab shows them beside the config); the others' as one
    ``log_metrics`` row, W&B's in its run summary too (the runs table's columns)."""
    from torchrl.record.loggers import TensorboardLogger, WandbLogger

    if isinstance(logger, TensorboardLogger):
        logger.experiment.add_hparams(hparams, scalars, run_name=".", global_step=step)
        return
    logger.log_metrics(scalars, step=step)
    if isinstance(logger, WandbLogger):
        logger.experiment.summary.update(scalars)


def log_summary(logger, summary: dict, step: int, hparams: dict, extra: dict, backend: str) -> bool:
    """A finished run's summary into its ``logger`` (:func:`write_summary`) at ``step``, its last iteration or
    epoch, once: a logger whose files every process restarts (:data:`RESTARTED_LOGGERS`) gets it whenever the
    run ends, into fresh files; another (W&B, whose run a resume continues) only when ``extra``, kept in the
    run's checkpoint, does not record it logged there at this step: a rerun of a finished run adds nothing, a
    run extended with more iterations logs its new result. Returns whether ``extra`` changed (the caller
    saves its checkpoint).

    >>> logged, extra = [], {}
    >>> class Logger:
    ...     def log_metrics(self, metrics, step):
    ...         logged.append((step, metrics))
    >>> [log_summary(Logger(), {"final_score": 70.0}, 4, {}, extra, "wandb") for _ in range(2)], logged, extra
    ([True, False], [(4, {'summary/final_score': 70.0})], {'summary_logged': {'wandb': 4}})
    """
    if backend not in RESTARTED_LOGGERS and extra.get("summary_logged", {}).get(backend) == step:
        return False
    write_summary(logger, summary_scalars(summary), step, hparams)
    if backend in RESTARTED_LOGGERS:
        return False
    extra.setdefault("summary_logged", {})[backend] = step
    return True


def make_logger(cfg: DictConfig, run_dir, exp_name: str, run_id: str | None = None):
    """A ``torchrl.record.loggers`` logger from ``cfg.logger`` (csv | wandb | tensorboard); ``run_id`` (W&B)
    resumes that W&B run instead of starting another (:func:`wandb_run_id`)."""
    import os

    from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

    if cfg.backend == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir))
    if cfg.backend == "tensorboard":
        return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir))
    if cfg.backend == "wandb":
        mode = os.environ.get("WANDB_MODE", cfg.mode)
        extra = {"id": run_id, "resume": "allow"} if run_id else {}
        return WandbLogger(exp_name=exp_name, save_dir=str(run_dir), project=cfg.project, offline=mode == "offline",
                           **extra)
    raise ValueError(f"unknown logger backend {cfg.backend!r}; valid choices: csv, wandb, tensorboard")
