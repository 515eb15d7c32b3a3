"""A run's TorchRL logger (csv | wandb | tensorboard) and what the run scripts write to it: the metrics rows
(:func:`logger_callback`), a resumed run's history (:func:`replay_history`), its config (:func:`log_config`)
and its summary (:func:`log_summary`).
"""
from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

__all__ = ["make_logger", "wandb_mode", "WANDB_MODES", "wandb_run_id", "wandb_run_id_of", "WANDB_ID_FILE",
           "RESTARTED_LOGGERS", "restart_logger_files", "logger_callback",
           "replay_history", "wandb_next_step", "run_hparams", "log_config", "SUMMARY_SKIPPED", "summary_scalars", "write_summary",
           "log_summary"]


#: W&B's modes (``wandb.init(mode=...)``); ``dryrun`` and ``run`` are ``WANDB_MODE``'s old names
WANDB_MODES = ("online", "offline", "disabled")
_WANDB_MODE_ALIASES = {"dryrun": "offline", "run": "online"}


def wandb_mode(configured: str | None) -> str:
    """The W&B mode a run uses: ``logger.mode`` when set, else ``$WANDB_MODE``, else ``offline``.

    >>> wandb_mode("disabled"), wandb_mode(None) in WANDB_MODES
    ('disabled', True)
    """
    import os

    mode = configured or os.environ.get("WANDB_MODE") or "offline"
    mode = _WANDB_MODE_ALIASES.get(mode, mode)
    if mode not in WANDB_MODES:
        raise ValueError(f"W&B mode {mode!r} (logger.mode or $WANDB_MODE) is not valid; valid choices: "
                         + ", ".join(WANDB_MODES))
    return mode


def make_logger(cfg: DictConfig, run_dir, exp_name: str, run_id: str | None = None):
    """A ``torchrl.record.loggers`` logger from ``cfg.logger`` (csv | wandb | tensorboard); ``run_id`` (W&B)
    resumes that W&B run instead of starting another (:func:`wandb_run_id`).

    W&B runs in :func:`wandb_mode` (passed to ``wandb.init``, so no environment variable is changed for the
    runs after this one), and a W&B run still open in this process (the previous job of a sequential
    multirun) is finished first: every job logs into a run of its own."""
    from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

    if cfg.backend == "csv":
        return CSVLogger(exp_name=exp_name, log_dir=str(run_dir))
    if cfg.backend == "tensorboard":
        return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir))
    if cfg.backend == "wandb":
        extra = {"id": run_id, "resume": "allow"} if run_id else {}
        return WandbLogger(exp_name=exp_name, save_dir=str(run_dir), project=cfg.project, offline=False,
                           mode=wandb_mode(cfg.get("mode")), reinit="finish_previous", **extra)
    raise ValueError(f"unknown logger backend {cfg.backend!r}; valid choices: csv, wandb, tensorboard")


def wandb_run_id(run_dir, config_key: str) -> str:
    """A W&B run id fixed by the run directory and the run's config key, so every process of one run (a
    resume, a rerun, more iterations) logs into the same W&B run (``resume="allow"``).

    >>> wandb_run_id("/runs/a", "k1") == wandb_run_id("/runs/a", "k1") != wandb_run_id("/runs/b", "k1")
    True
    """
    import hashlib
    from pathlib import Path

    return hashlib.sha256(f"{Path(run_dir).resolve()}|{config_key}".encode()).hexdigest()[:16]


#: where a run directory keeps its W&B run id (a text file): :func:`wandb_run_id_of`
WANDB_ID_FILE = ".wandb_run_id"


def wandb_run_id_of(run_dir, config_key: str, restart: bool) -> str:
    """The W&B run id of the run in ``run_dir``, kept in its :data:`WANDB_ID_FILE`: a run that resumes (or
    reruns) logs into the W&B run it started; one started over (``restart``: ``resume=false``) gets a new id,
    which its later resumes use, so they never write into the W&B run of the run it discarded. A run's first
    id is :func:`wandb_run_id`'s.

    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> first = wandb_run_id_of(d, "k1", restart=False)
    >>> first == wandb_run_id(d, "k1") == wandb_run_id_of(d, "k1", restart=False)
    True
    >>> again = wandb_run_id_of(d, "k1", restart=True)
    >>> again != first and wandb_run_id_of(d, "k1", restart=False) == again
    True
    """
    import re
    import secrets
    from pathlib import Path

    path = Path(run_dir) / WANDB_ID_FILE
    if not restart and path.is_file():
        stored = path.read_text().strip()
        if re.fullmatch(r"[0-9a-f]{16}", stored):
            return stored
    run_id = secrets.token_hex(8) if restart else wandb_run_id(run_dir, config_key)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(run_id + "\n")
    return run_id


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


def wandb_next_step(logger) -> int | None:
    """The first step a W&B ``logger``'s run does not have, for :func:`replay_history`'s ``from_step``: one
    past the ``step`` its summary holds (TorchRL logs the iteration as the metric ``step``; W&B's own row
    counter ``run.step`` is another number, moved by every row the summary adds too); 1 for a new or offline
    run, whose summary W&B cannot know; ``None`` for the other loggers."""
    from torchrl.record.loggers import WandbLogger

    if not isinstance(logger, WandbLogger):
        return None
    last = logger.experiment.summary.get("step", 0)
    return int(last) + 1 if isinstance(last, (int, float)) else 1


def logger_callback(logger):
    """``(metrics: dict, step: int) -> None`` writing one row of metrics to a TorchRL ``logger`` in one call
    (``log_metrics``: one W&B history row per iteration, not one per metric): the ``log`` of
    :class:`~torchrl_bies.trainers.ESLoop` and :class:`~torchrl_bies.trainers.MOPOTrainer`."""
    return lambda metrics, step: logger.log_metrics({k: float(v) for k, v in metrics.items()}, step=step)


def replay_history(history: list[dict], log, step_key: str, extra: dict, backend: str, from_step: int | None = None
                   ) -> int:
    """A resumed run replays its ``history`` (metrics rows, ``row[step_key]`` the step) into ``log`` first,
    when its logger's files were restarted (:data:`RESTARTED_LOGGERS`) or it is now logged to another
    backend (``logger=wandb`` after a csv run), so the logger holds the whole curve, not only what is still
    to come; ``extra`` (kept in the run's checkpoint) records the backend. Returns the number of rows replayed.

    ``from_step``: the rows from that step on are replayed even into the same backend. W&B buffers what it is
    given, so a ``kill -9`` loses the iterations it had not written yet although the checkpoint has them: a
    resumed W&B run passes its run's first missing step (:func:`wandb_next_step`; 1 offline, where W&B
    cannot know it: ``wandb sync`` then keeps what the earlier process's file lacks).

    >>> logged, extra = [], {"logger": "csv"}
    >>> replay_history([{"epoch": 1, "loss": 0.5, "score": None}], lambda m, s: logged.append((s, m)), "epoch",
    ...                extra, "wandb"), logged, extra
    (1, [(1, {'epoch': 1, 'loss': 0.5})], {'logger': 'wandb'})
    >>> replay_history([{"epoch": 1, "loss": 0.5}], lambda m, s: logged.append((s, m)), "epoch", extra, "wandb")
    0
    >>> replay_history([{"epoch": 1}, {"epoch": 2}], lambda m, s: logged.append((s, m)), "epoch", extra, "wandb",
    ...                from_step=2), logged[-1]
    (1, (2, {'epoch': 2}))
    """
    replayed = 0
    start = None if backend in RESTARTED_LOGGERS or extra.get("logger") != backend else from_step
    if backend in RESTARTED_LOGGERS or extra.get("logger") != backend or from_step is not None:
        for row in history:
            if start is None or row[step_key] >= start:
                log({k: v for k, v in row.items() if v is not None}, row[step_key])
                replayed += 1
    extra["logger"] = backend
    return replayed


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
