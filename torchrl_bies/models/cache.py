"""Trained S-MDP ensembles on disk: saved once per dataset, seed and configuration, then reused.

A saved model is a plain dict (``state_dict``, configs, training report, the
dataset statistics BiES needs) loadable with ``torch.load(weights_only=True)``.
The cache key hashes the dataset fingerprint, the model and training configs
(seed included), so every algorithm and ablation on one dataset shares one
S-MDP; changing any of them trains a new one.

Example:
    >>> from torchrl_bies.data import load_offline_data  # doctest: +SKIP
    >>> data = load_offline_data("hopper", "medium")  # doctest: +SKIP
    >>> model, info = fit_or_load_ensemble(data, TrainConfig(seed=0))  # doctest: +SKIP
    >>> info["cache_hit"]  # doctest: +SKIP
    False
"""
from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import logging
import math
import warnings
from pathlib import Path

import torch

from torchrl_bies.checkpoint import atomic_copy, atomic_save, file_lock, remove_abandoned_builds
from torchrl_bies.digests import add_to_manifest, bytes_sha256, manifest_problem, tensors_sha256
from torchrl_bies.data.offline import OfflineData
from torchrl_bies.data.root import data_root, model_stores
from torchrl_bies.models.ensemble import EnsembleConfig, GaussianEnsemble
from torchrl_bies.models.trainer import TrainConfig, fit_ensemble, omit_original_values

__all__ = ["fit_or_load_ensemble", "save_ensemble", "load_ensemble", "ensemble_cache_path", "stored_ensemble",
           "EnsembleFileError", "SMDPTrainingError", "SMDPNotTrainedError", "SMDPTrainingWarning", "TRAIN_CHOICES",
           "smdp_problem", "snapshot_budgets", "store_snapshots"]

log = logging.getLogger(__name__)


def _config_dict(cfg) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def ensemble_cache_key(data: OfflineData, model_cfg: EnsembleConfig, train_cfg: TrainConfig) -> str:
    """The JSON whose hash names a trained ensemble: the dataset (id, fingerprint) and the configs as trained.
    Options at their value from before they existed are left out, so adding an option keeps every cached
    and shipped S-MDP: a step cap that became epochs, ``holdout_unit="rows"``, a constant learning rate,
    PyTorch's default Adam kernel."""
    train = _config_dict(train_cfg.epoch_budget(len(data)))  # as trained; a wall-time cap is part of it
    if train.get("max_gradient_steps") is None:
        train.pop("max_gradient_steps", None)
    train = omit_original_values(train)
    return json.dumps({"data": data.dataset_id, "fingerprint": data.fingerprint,
                       "model": _config_dict(model_cfg), "train": train}, sort_keys=True)


def ensemble_cache_path(data: OfflineData, model_cfg: EnsembleConfig, train_cfg: TrainConfig,
                        root=None) -> Path:
    """Where the ensemble trained on ``data`` with these configs is (or will be) saved."""
    digest = hashlib.sha1(ensemble_cache_key(data, model_cfg, train_cfg).encode()).hexdigest()[:16]
    name = data.dataset_id.replace("/", "__")
    return data_root(root) / "models" / f"{name}-seed{train_cfg.seed}-{digest}" / "ensemble.pt"


def stored_ensemble(path: Path) -> Path | None:
    """The file for cache ``path`` in the cache itself or in a model store
    (:func:`torchrl_bies.data.root.model_stores`)."""
    if path.is_file():
        return path
    for store in model_stores():
        candidate = store / path.parent.name / path.name
        if candidate.is_file():
            return candidate
    return None


def store_snapshots(store: Path, cache: Path, of: str | None = None) -> list[Path]:
    """Copies into the model store ``store`` each ensemble under ``cache`` that is a snapshot (``snapshot_of``,
    ``model.snapshots``) of a model the store holds (only of the model ``of``, if given), with its digest in the
    store's manifest; returns the stored files. Snapshots a training took before a resume are found too: its
    report names only those of its last piece. Ensembles are read with :func:`load_ensemble` (no pickle)."""
    held = {d.name for d in store.iterdir() if (d / "ensemble.pt").is_file()} if store.is_dir() else set()
    wanted = held if of is None else held & {of}
    stored = []
    for folder in sorted(p for p in cache.iterdir() if p.is_dir() and p.name not in held) if cache.is_dir() else []:
        if not (folder / "ensemble.pt").is_file():
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # an old file without a digest: still only read for its info
                _, info = load_ensemble(folder / "ensemble.pt")
        except EnsembleFileError as err:  # never stored; another model's broken file does not stop the others
            log.warning("not stored: %s", err)
            continue
        if info.get("snapshot_of") in wanted:
            target = atomic_copy(folder / "ensemble.pt", store / folder.name / "ensemble.pt")
            add_to_manifest(store, target)
            stored.append(target)
    return stored


class EnsembleFileError(ValueError):
    """A saved ensemble that cannot be used: unreadable, non-finite, or not the content it was written with.

    Attributes:
        path: the file.
        reason: what is wrong with it, in a few words.
    """

    def __init__(self, path: Path, reason: str):
        self.path, self.reason = Path(path), reason
        super().__init__(f"corrupt saved ensemble {path}: {reason}; delete its folder to train the S-MDP again")


class SMDPTrainingError(RuntimeError):
    """A training that produced a broken S-MDP (non-finite weights or an absurd holdout MSE): never cached."""


class SMDPNotTrainedError(LookupError):
    """``train="never"``: the S-MDP is in no cache and no model store."""


class SMDPTrainingWarning(UserWarning):
    """An S-MDP training starts (20–65 minutes on one CPU thread at the default recipe, S20; twice that with ``model=reference``)."""


#: ``train=`` of :func:`fit_or_load_ensemble`: ``auto`` loads, else trains (with a warning); ``never`` loads,
#: else raises :class:`SMDPNotTrainedError`
TRAIN_CHOICES = ("auto", "never")


def _blob_digest(blob: dict) -> str:
    """SHA-256 over what a saved ensemble holds (weights, dims, configs, training report)."""
    return tensors_sha256(blob["state_dict"], {k: blob[k] for k in ("obs_dim", "act_dim", "config", "info")})


def save_ensemble(path: str | Path, model: GaussianEnsemble, info: dict) -> None:
    """Writes the ensemble and ``info`` (plain Python / tensors) atomically, with the SHA-256 of its content
    (``"sha256"``), which :func:`load_ensemble` checks."""
    blob = {"obs_dim": model.obs_dim, "act_dim": model.act_dim, "config": _config_dict(model.config),
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()}, "info": info}
    blob["sha256"] = _blob_digest(blob)
    atomic_save(blob, path)


_UNCHECKED: set[str] = set()  # files saved before digests, warned about once per process


def load_ensemble(path: str | Path, device=None, store: str | Path | None = None) -> tuple[GaussianEnsemble, dict]:
    """Loads a saved ensemble (``weights_only=True``) after checking its content; returns it with its ``info``.

    Args:
        path: the ``ensemble.pt``.
        device: where the model goes.
        store: the model store ``path`` lies in, if any: its ``MANIFEST.sha256`` must list the file's
            SHA-256 (:mod:`torchrl_bies.digests`).

    Raises:
        FileNotFoundError: no file at ``path``.
        EnsembleFileError: unreadable, not the bytes its store lists, not the content its digest says (a
            flipped byte, a zeroed or rescaled layer), or non-finite weights.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no saved ensemble at {path}")
    raw = path.read_bytes()  # read once: the bytes checked are the bytes loaded
    if store is not None and (problem := manifest_problem(store, path, bytes_sha256(raw))):
        raise EnsembleFileError(path, problem)
    try:
        blob = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
        stored = blob.get("sha256")
        if stored is not None and stored != _blob_digest(blob):
            raise EnsembleFileError(path, "its content differs from the SHA-256 it was saved with")
        cfg = dict(blob["config"])
        model = GaussianEnsemble(blob["obs_dim"], blob["act_dim"], **cfg)
        model.load_state_dict(blob["state_dict"])
    except EnsembleFileError:
        raise
    except Exception as err:  # noqa: BLE001 - any failure here means an unusable file
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise EnsembleFileError(path, f"{type(err).__name__}: {first}") from None
    bad = [k for k, v in blob["state_dict"].items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:  # a model of NaNs would give J = 0 everywhere and a run that looks fine
        raise EnsembleFileError(path, f"non-finite weights in {', '.join(bad[:3])}")
    if stored is None and store is None and str(path) not in _UNCHECKED:
        _UNCHECKED.add(str(path))
        log.warning("%s was saved without a content digest (before torchrl_bies wrote them): loaded unchecked; "
                    "delete its folder to train it again with one", path)
    return model.to(device or "cpu").eval(), blob["info"]


#: a holdout MSE this many times that of predicting the mean target is a broken model, not a poor one
ABSURD_MSE_RATIO = 100.0


def smdp_problem(model: GaussianEnsemble, holdout_mse: list[float], baseline_mse: float) -> str | None:
    """Why a freshly trained ensemble is broken, or ``None``: non-finite weights (a diverged training, e.g.
    ``model.train.lr=1e6``: the variance bounds become NaN), a non-finite holdout MSE, or one above
    :data:`ABSURD_MSE_RATIO` times ``baseline_mse`` (that of predicting every target's mean).

    >>> m = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=(4,), weight_decay=(0.0, 0.0))
    >>> smdp_problem(m, [0.1, 0.2], baseline_mse=0.5) is None
    True
    >>> smdp_problem(m, [0.1, 80.0], baseline_mse=0.5)
    'holdout MSE up to 80 (160x that of predicting the mean)'
    """
    bad = [k for k, v in model.state_dict().items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        return f"non-finite weights in {', '.join(bad[:3])}"
    worst = max(holdout_mse)
    if not math.isfinite(worst):
        return f"holdout MSE {worst}"
    if baseline_mse > 0 and worst > ABSURD_MSE_RATIO * baseline_mse:
        return f"holdout MSE up to {worst:.3g} ({worst / baseline_mse:.0f}x that of predicting the mean)"
    return None


def check_train_choice(train: str) -> None:
    """Refuses a ``train=`` outside :data:`TRAIN_CHOICES`, naming them.

    >>> check_train_choice("sometimes")
    Traceback (most recent call last):
    ValueError: train='sometimes': valid choices: auto, never
    """
    if train not in TRAIN_CHOICES:
        raise ValueError(f"train={train!r}: valid choices: {', '.join(TRAIN_CHOICES)}")


def snapshot_budgets(data: OfflineData, train_cfg: TrainConfig, snapshots) -> dict[int, TrainConfig]:
    """``{epoch cap: training config}`` of the shorter recipes ``snapshots`` names (gradient-step budgets,
    ``max_gradient_steps`` values) on ``data``: each is ``train_cfg`` with that budget, trained for that many
    whole epochs; validated before any training.

    >>> class Rows:  # a 1M-row dataset: 3,887 batches of 256 per epoch after the 5,000-row holdout
    ...     def __len__(self): return 1_000_000
    >>> cfg = TrainConfig(max_gradient_steps=155_480, max_holdout=5000)
    >>> {e: c.max_gradient_steps for e, c in snapshot_budgets(Rows(), cfg, [38_870, 77_740]).items()}
    {10: 38870, 20: 77740}
    >>> snapshot_budgets(Rows(), cfg, [155_480])  # the training itself: nothing to snapshot
    {}
    """
    budgets = [int(s) for s in snapshots]
    if not budgets:
        return {}
    if any(b < 1 for b in budgets):
        raise ValueError(f"model.snapshots={budgets}: gradient-step budgets must be >= 1")
    if train_cfg.lr_schedule != "constant" or train_cfg.max_time_s is not None:
        raise ValueError(f"model.snapshots={budgets}: snapshots need a constant learning rate and no wall-time cap "
                         f"(lr_schedule={train_cfg.lr_schedule!r}, max_time_s={train_cfg.max_time_s}): otherwise "
                         f"a longer run's first epochs are not the shorter run")
    full = train_cfg.epoch_budget(len(data)).max_epochs
    caps = {}
    for b in budgets:
        short = dataclasses.replace(train_cfg, max_gradient_steps=b)
        epochs = short.epoch_budget(len(data)).max_epochs
        if full is not None and epochs >= full:  # its key is this training's own: the S-MDP is that snapshot
            log.info("model.snapshots: a budget of %d gradient steps trains %d epochs on these %d rows, as many as "
                     "the training itself (%d): no snapshot needed", b, epochs, len(data), full)
            continue
        caps[epochs] = short
    return caps


def fit_or_load_ensemble(data: OfflineData, train_cfg: TrainConfig | None = None,
                         model_cfg: EnsembleConfig | None = None, device=None, root=None,
                         progress: bool = True, cache: bool = True, train: str = "auto", snapshots=()
                         ) -> tuple[GaussianEnsemble, dict]:
    """The S-MDP ensemble of ``data``: loaded from the cache or a model store, or trained and saved.

    A training announces itself with an :class:`SMDPTrainingWarning` (and a log line) before it starts, with
    or without a terminal; ``train="never"`` raises :class:`SMDPNotTrainedError` instead of training.

    ``snapshots`` (gradient-step budgets shorter than ``train_cfg``'s) also saves, while this ensemble trains,
    the ensemble each shorter budget would have trained, bit for bit (:func:`fit_ensemble`'s snapshots), in
    the cache under that budget's own key: a later run with ``model.train.max_gradient_steps`` at that budget
    loads it instead of training. ``info["snapshots"]`` names the ones saved or already there.

    Returns:
        ``(model, info)`` with ``info`` holding ``cache_hit``, ``path``, the training report
        (``holdout_mse``, ``elites``, ``epochs``, ``wall_time_s``, ...).
    """
    check_train_choice(train)
    train_cfg = train_cfg or TrainConfig()
    model_cfg = model_cfg or EnsembleConfig()
    caps = snapshot_budgets(data, train_cfg, snapshots)
    if caps and not cache:
        raise ValueError("model.snapshots saves shorter recipes' ensembles in the cache: it needs model.cache=true")
    path = ensemble_cache_path(data, model_cfg, train_cfg, root)
    found = stored_ensemble(path) if cache else None
    if found is not None and (loaded := _load_found(found, path, device)) is not None:
        missing = [c.max_gradient_steps for c in caps.values()
                   if stored_ensemble(ensemble_cache_path(data, model_cfg, c, root)) is None]
        if missing:
            log.warning("no snapshot for budgets %s: the S-MDP %s is already trained (snapshots are taken while it "
                        "trains; delete its folder to train it again)", missing, path.parent.name)
        return loaded
    if not cache:
        return _fit_and_save(data, train_cfg, model_cfg, device, progress, cache, path, train)
    with file_lock(path):  # another process may be training this very model: wait for it
        if path.is_file():
            return _load_found(path, path, device)
        # the lock's holder is gone: what a killed training left (partial.pt.tmp-<pid>-…) is debris
        remove_abandoned_builds(path.parent, held=True)
        return _fit_and_save(data, train_cfg, model_cfg, device, progress, cache, path, train,
                             {e: (c, ensemble_cache_path(data, model_cfg, c, root)) for e, c in caps.items()})


def _announce_training(data: OfflineData, train_cfg: TrainConfig, path: Path, train: str) -> None:
    """Refuses (``train="never"``) or warns that the S-MDP of ``path`` is about to be trained."""
    where = "the cache" + "".join(f", {store}" for store in model_stores())
    if train == "never":
        raise SMDPNotTrainedError(f"no S-MDP {path.parent.name} of {data.dataset_id} in {where} (train='never'): "
                                  "train it once with examples/train_smdp.py (the same env=, data=, seed= and "
                                  "model options), or pass train='auto'")
    resumed = " (resuming its checkpoint)" if path.with_name("partial.pt").is_file() else ""
    message = (f"training the S-MDP of {data.dataset_id} (seed {train_cfg.seed}){resumed}: it is in no "
               f"model store and not in {path.parent.parent}; at the default recipe (S20) this takes "
               f"20-65 minutes on one CPU thread, twice that with model=reference (pass train='never' to refuse instead)")
    log.warning(message)
    warnings.warn(message, SMDPTrainingWarning, stacklevel=4)


def _load_found(found: Path, path: Path, device):
    """``(model, info)`` of the file ``stored_ensemble`` found; a broken copy in a model store is warned
    about and ``None`` returned (the caller trains instead), a broken cache file refused."""
    store = None if found == path else found.parent.parent
    try:
        model, info = load_ensemble(found, device, store=store)
    except EnsembleFileError as err:
        if store is None:
            raise
        log.warning("the stored S-MDP %s is not usable (%s): training it instead", found, err.reason)
        return None
    log.info("S-MDP cache hit: %s", found)
    return model, {**info, "cache_hit": True, "path": str(found)}


def _report_info(report, data: OfflineData, train_cfg: TrainConfig) -> dict:
    """The ``info`` saved with an ensemble: its training report, the per-epoch history in short, its
    dataset and training config."""
    info = {k: v for k, v in dataclasses.asdict(report).items() if k != "history"}
    info["history"] = [{"epoch": h["epoch"], "train_loss": h["train_loss"],
                        "holdout_mse_mean": float(sum(h["holdout_mse"]) / len(h["holdout_mse"])),
                        "time_s": h["time_s"], "threads": h.get("threads")}  # threads: not in older checkpoints
                       for h in report.history]
    info.update(dataset_id=data.dataset_id, train_config=_config_dict(train_cfg))
    return info


def _broken(model: GaussianEnsemble, info: dict, data: OfflineData) -> str | None:
    _, targets = GaussianEnsemble.inputs_targets(data.data[:])
    return smdp_problem(model, info["holdout_mse"], float(targets.double().var(0).mean()))


def _fit_and_save(data, train_cfg, model_cfg, device, progress, cache, path, train, snapshots=None):
    _announce_training(data, train_cfg, path, train)
    obs_dim = data.data["observation"].shape[-1]
    act_dim = data.data["action"].shape[-1]
    snapshots = snapshots or {}
    saved = []

    def save_snapshot(model, report):  # the ensemble of each shorter budget this one is, under that budget's key
        for cap, (short_cfg, short_path) in snapshots.items():
            if not (cap == report.epochs or report.stopped_by == "early_stopping" and cap >= report.epochs):
                continue
            if stored_ensemble(short_path) is None:
                info = {**_report_info(report, data, short_cfg), "snapshot_of": path.parent.name}
                if problem := _broken(model, info, data):
                    log.warning("snapshot %s not saved: it is broken (%s)", short_path.parent.name, problem)
                    continue
                # no lock: a process training this budget on its own holds it for hours, and makes the same bits
                save_ensemble(short_path, model, info)  # atomic: a reader sees the whole file or none
                log.info("S-MDP snapshot saved (max_gradient_steps=%d, %d epochs): %s", short_cfg.max_gradient_steps,
                         report.epochs, short_path)
            saved.append(short_path.parent.name)

    with torch.random.fork_rng(devices=[]):  # training leaves the caller's global RNG as it found it
        torch.manual_seed(train_cfg.seed)
        model = GaussianEnsemble(obs_dim, act_dim, **{k: v for k, v in dataclasses.asdict(model_cfg).items()})
        model.to(device or "cpu")
        # a killed training resumes from its per-epoch checkpoint next to the final file
        report = fit_ensemble(model, data.data[:], train_cfg, device=device, progress=progress,
                              checkpoint=path.with_name("partial.pt") if cache else None,
                              snapshot_epochs=list(snapshots), on_snapshot=save_snapshot if snapshots else None)
    for cap, (short_cfg, short_path) in snapshots.items():  # a resumed training's caps before its checkpoint
        if short_path.parent.name not in saved and stored_ensemble(short_path) is not None:
            saved.append(short_path.parent.name)  # handed over before the kill
        elif short_path.parent.name not in saved:
            log.warning("no snapshot for max_gradient_steps=%d (epoch %d): the training resumed after it or stopped "
                        "before it", short_cfg.max_gradient_steps, cap)
    info = _report_info(report, data, train_cfg)
    if problem := _broken(model, info, data):
        raise SMDPTrainingError(f"the S-MDP trained on {data.dataset_id} is broken ({problem}): it was not cached; "
                                f"a smaller learning rate (model.train.lr={train_cfg.lr:g}) or more epochs may help")
    if cache:
        save_ensemble(path, model, info)
    return model.eval(), {**info, "cache_hit": False, "path": str(path), "snapshots": sorted(set(saved))}
