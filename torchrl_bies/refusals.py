"""What a script refuses, in one line: its errors for the user, one run per run directory, and a bad config
before its first steps (:func:`start_run`).

A refusal names what is wrong and what to do (``error: …``, non-zero exit) instead of a traceback:
a config value out of range, a dataset that cannot be used, a damaged or edited cache file, a
training that diverged, a run directory another run holds, a disk that is full or not writable.
Anything else is a bug and keeps its traceback.

Example (a Hydra script; the configs' ``hydra.run.dir`` needs the ``run_tag`` resolver registered first)::

    register_resolvers()  # torchrl_bies.run_identity, at the script's import

    @hydra.main(config_path="../torchrl_bies/conf", config_name="config", version_base="1.3")
    @guarded_run  # below hydra.main: it needs the run directory Hydra made
    def main(cfg): ...
"""
from __future__ import annotations

import contextlib
import functools
import logging
from pathlib import Path

import torch

from torchrl_bies.checkpoint import CheckpointError, RunDirBusy, load_checkpoint, lock_run_dir, remove_abandoned_builds
from torchrl_bies.data.errors import OfflineDataError
from torchrl_bies.models.cache import EnsembleFileError, SMDPNotTrainedError, SMDPTrainingError
from torchrl_bies.runtime import configure_threads, flush_denormals, launcher_jobs
from torchrl_bies.seeding import run_seeds
from torchrl_bies.validation import ConfigError, validate_run_config

__all__ = ["USER_ERRORS", "one_line", "one_line_errors", "guarded_run", "start_run", "check_resume", "RUN_HYDRA_DIR"]

log = logging.getLogger(__name__)

#: errors whose message is for the user (it says what is wrong and what to do)
USER_ERRORS = (ConfigError, OfflineDataError, CheckpointError, EnsembleFileError, SMDPTrainingError,
               SMDPNotTrainedError, RunDirBusy, FloatingPointError, OSError)


def one_line(err: BaseException) -> str:
    """The first line of ``err``'s message; an ``OSError`` without one of ours gets its file and a remedy.

    >>> one_line(PermissionError(13, "Permission denied", "/data/buffers"))
    '/data/buffers is not writable (Permission denied): point TORCHRL_BIES_DATA at a writable folder'
    """
    if isinstance(err, OSError) and err.filename is not None and err.strerror and \
            str(err.filename) not in err.strerror:
        if isinstance(err, PermissionError) or err.errno == 30:  # EROFS
            return f"{err.filename} is not writable ({err.strerror}): point TORCHRL_BIES_DATA at a writable folder"
        if err.errno == 28:  # ENOSPC
            return f"no space left for {err.filename}: free some, or point TORCHRL_BIES_DATA at another disk"
        return f"{err.filename}: {err.strerror}"
    text = (err.strerror if isinstance(err, OSError) and err.strerror else str(err)).strip()
    return text.splitlines()[0] if text else type(err).__name__


@contextlib.contextmanager
def one_line_errors():
    """Turns :data:`USER_ERRORS` raised inside into ``SystemExit("error: <one line>")``."""
    try:
        yield
    except USER_ERRORS as err:
        raise SystemExit(f"error: {one_line(err)}") from None


def guarded_run(task):
    """Wraps a Hydra task: it holds its run directory (a second run there refuses), removes what a killed
    run left there (``checkpoint.pt.tmp-…``), and refuses with one line (:func:`one_line_errors`)."""
    @functools.wraps(task)
    def run(cfg):
        from hydra.core.hydra_config import HydraConfig

        run_dir = Path(HydraConfig.get().runtime.output_dir)
        with one_line_errors():
            try:
                lock_run_dir(run_dir)
                if removed := remove_abandoned_builds(run_dir, held=True):
                    log.info("removed %d temporary file(s) a killed run left in %s", removed, run_dir)
                return task(cfg)
            except (*USER_ERRORS, SystemExit) as err:
                if not isinstance(err, SystemExit) or err.code not in (0, None):
                    _restore_run_config(run_dir)  # a refused command does not stay the directory's config
                raise
    return run


def start_run(cfg):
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
    try:
        validate_run_config(cfg)
        refuse_added_keys(_task_overrides(), cfg)
    except ConfigError as err:
        raise SystemExit(f"error: {err}") from None
    threads = configure_threads(cfg.threads, launcher_jobs())
    flush_denormals()
    seeds = run_seeds(cfg.seed)
    torch.manual_seed(seeds.run)
    return threads, seeds


#: a run directory's copy of the ``.hydra/`` of the last command that ran there (:func:`check_resume`)
RUN_HYDRA_DIR = ".hydra.run"


def check_resume(run_dir, config_key: str, resume: bool) -> bool:
    """Whether the run in ``run_dir`` resumes from its ``checkpoint.pt``, decided before any data or model
    work: ``resume=false`` removes the checkpoint; a checkpoint another configuration wrote is refused now
    (:class:`~torchrl_bies.checkpoint.CheckpointError`), not after the dataset and the S-MDP. A command that
    goes on is kept as the directory's last one (its ``.hydra/`` copied to :data:`RUN_HYDRA_DIR`): Hydra
    rewrites ``.hydra/`` with every command, and :func:`guarded_run` puts this copy back when one is refused
    (here, by the config check, or because the directory is busy), so the directory's config describes its
    results.

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> check_resume(d, "k1", resume=True)  # nothing to resume
    False
    >>> _ = torch.save({"config_key": "k1"}, d / "checkpoint.pt")
    >>> check_resume(d, "k1", resume=True)
    True
    >>> try:
    ...     check_resume(d, "k2", resume=True)
    ... except CheckpointError as err:
    ...     "another configuration" in str(err)
    True
    """
    import shutil

    run_dir = Path(run_dir)
    checkpoint, hydra_dir, kept = run_dir / "checkpoint.pt", run_dir / ".hydra", run_dir / RUN_HYDRA_DIR
    if not resume:
        checkpoint.unlink(missing_ok=True)
    if checkpoint.is_file():
        load_checkpoint(checkpoint, config_key=config_key)  # a refusal: guarded_run puts .hydra/ back
    if hydra_dir.is_dir():
        shutil.rmtree(kept, ignore_errors=True)
        shutil.copytree(hydra_dir, kept)
    return checkpoint.is_file()


def _restore_run_config(run_dir: Path) -> None:
    """``.hydra/`` back to the copy of the command that last ran in ``run_dir`` (:func:`check_resume`), if any."""
    import shutil

    kept, hydra_dir = run_dir / RUN_HYDRA_DIR, run_dir / ".hydra"
    if kept.is_dir():
        shutil.rmtree(hydra_dir, ignore_errors=True)
        shutil.copytree(kept, hydra_dir)


def _task_overrides() -> list[str]:
    """This Hydra job's command-line overrides (none outside a Hydra app)."""
    from hydra.core.hydra_config import HydraConfig

    return list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []


def _group_keys(section: str) -> set[str]:
    """Every dotted key the shipped configs of group ``section`` (``algo``, ``model``, ...) define, its
    sub-groups' (``algo/bc``: ``bc.steps``) too, read from their YAML files."""
    from omegaconf import OmegaConf

    from torchrl_bies.config import CONFIG_DIR

    def leaves(node, prefix):
        for k, v in node.items():
            if k == "defaults":
                continue
            yield f"{prefix}{k}"
            if OmegaConf.is_dict(v):
                yield from leaves(v, f"{prefix}{k}.")

    root, keys = Path(CONFIG_DIR) / section, set()
    for path in root.rglob("*.yaml") if root.is_dir() else ():
        sub = path.parent.relative_to(root).parts
        keys.update(leaves(OmegaConf.load(path), "".join(f"{part}." for part in sub)))
    return keys


def refuse_added_keys(overrides: list[str], cfg) -> None:
    """Refuses (:class:`~torchrl_bies.validation.ConfigError`) a ``+key=value`` override that adds a key no
    shipped config of its group has: ``+algo.sigmaa=0.1`` would run the default σ under a typo's name, while
    ``+algo.crn=pairs`` (an option other algo configs set) passes. Config groups (``+experiment=quick``),
    Hydra's own keys and ``++key=value`` (add or override, on purpose) pass too.

    >>> from omegaconf import OmegaConf
    >>> cfg = OmegaConf.create({"algo": {"sigma": 0.02, "lr": 0.01, "sigmaa": 0.1}})
    >>> refuse_added_keys(["+experiment=quick", "algo.sigma=0.05", "++algo.sigmaa=0.1", "+algo.crn=pairs"], cfg)
    >>> refuse_added_keys(["+algo.sigmaa=0.1"], cfg)
    Traceback (most recent call last):
    ...
    torchrl_bies.validation.ConfigError: +algo.sigmaa=0.1 adds 'algo.sigmaa', which the config does not have (a typo?); the keys of algo are: lr, sigma
    """
    from omegaconf import OmegaConf

    for override in overrides:
        if not override.startswith("+") or override.startswith("++"):
            continue
        key = override[1:].split("=", 1)[0]
        if "." not in key or key.startswith("hydra.") or "/" in key:  # a group, or Hydra's own
            continue
        section, rest = key.split(".", 1)
        if rest in _group_keys(section):
            continue
        parent, leaf = key.rsplit(".", 1)
        node = OmegaConf.select(cfg, parent)
        known = sorted(k for k in node.keys() if k != leaf) if OmegaConf.is_dict(node) else []
        raise ConfigError(f"{override} adds {key!r}, which the config does not have (a typo?); "
                          + (f"the keys of {parent} are: {', '.join(known)}" if known else
                             f"{parent} is not a section of the config"))
