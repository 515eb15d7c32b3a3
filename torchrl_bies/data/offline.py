"""One entry point for offline data: ``load_offline_data(env, level, source=...)``.

Every source ends as the same thing: a TorchRL ``TensorDictReplayBuffer``
over a memory-mapped ``TensorStorage`` in TorchRL's key layout
(``observation, action, ("next", observation|reward|terminated|truncated|done),
episode``; float32 floats), holding only rows whose next observation is real,
plus the :class:`DatasetStats` BiES needs (state mean/variance, the episode
start states ρ₀, reference scores).

Sources:

- ``generated`` (default, offline): datasets the project generates from its
  shipped behaviour snapshots (:mod:`torchrl_bies.data.generate`), read with the
  project's Minari reader;
- ``minari``: a Minari dataset id (default ``mujoco/<env>/<level>-v0``) from the
  local Minari cache, or downloaded by Minari when the network allows;
- ``d4rl``: a local D4RL HDF5 file (``path=``) or a D4RL id (default
  ``<env>-<level>-v2``) through ``D4RLExperienceReplay``.

The memory map is cached under ``<data root>/buffers/`` and rebuilt when the
source's content changes (a byte-identical regeneration or copy keeps the cache, and the S-MDPs
keyed by it). Its ``manifest.json``, written when it is built, lists every file with its size and
SHA-256 and every array with its dtype and shape: a load checks the files against it and maps the
arrays itself (never through a pickle), so a damaged or edited array is rebuilt from the source and
a file the build did not write (a planted pickle) is refused, unread.

Example:
    >>> data = load_offline_data("hopper", "random", num_steps=2000, root="/tmp/tb_doc")  # doctest: +SKIP
    >>> batch = data.buffer.sample(256)  # doctest: +SKIP
    >>> data.stats.init_states.shape  # doctest: +SKIP
    torch.Size([89, 11])
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import pickle
import os
import shutil
import uuid
from pathlib import Path

import torch
from tensordict import MemoryMappedTensor, TensorDict
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import RandomSampler

from torchrl_bies.data.d4rl import OfflineDataError, load_d4rl_replay, read_d4rl_hdf5
from torchrl_bies.data.generate import DEFAULT_STEPS, generate_dataset
from torchrl_bies.data.minari_io import (_minari_root, episodes_to_tensordict, minari_dataset_path,
                                        read_minari_dataset)
from torchrl_bies.checkpoint import atomic_write_text, check_free_space, file_lock, remove_abandoned_builds
from torchrl_bies.digests import bytes_sha256, file_sha256
from torchrl_bies.tasks import (D4RL_REF_SCORES, ENVS, action_bounds, check_dims, check_env,
                                        check_level, gym_id, normalized_score)
from torchrl_bies.data.root import data_root

log = logging.getLogger(__name__)

__all__ = ["load_offline_data", "OfflineData", "DatasetStats", "SOURCES", "OfflineDataError"]

SOURCES = ("generated", "minari", "d4rl")
NONFINITE = ("raise", "drop")


@dataclasses.dataclass
class DatasetStats:
    """What BiES and the reports need to know about a dataset.

    Attributes:
        obs_mean: per-dimension state mean over the kept rows.
        obs_var: per-dimension state variance over the kept rows.
        init_states: ρ₀, the first observation of every episode, ``[n_episodes, obs_dim]``.
        episode_returns: undiscounted return of every episode (all its rows).
        episode_lengths: length of every episode.
        ref_scores: ``(ref_min, ref_max)`` used by :meth:`normalized_score`.
        ref_source: where ``ref_scores`` come from (``"d4rl"`` or ``"minari metadata"``).
        num_transitions: rows in the buffer.
        num_episodes: episodes in the dataset.
    """

    obs_mean: torch.Tensor
    obs_var: torch.Tensor
    init_states: torch.Tensor
    episode_returns: torch.Tensor
    episode_lengths: torch.Tensor
    ref_scores: tuple[float, float]
    ref_source: str
    num_transitions: int
    num_episodes: int

    def normalized_score(self, ret):
        """``100 (ret - ref_min) / (ref_max - ref_min)``."""
        return normalized_score("", ret, self.ref_scores)


@dataclasses.dataclass
class OfflineData:
    """A loaded dataset: the replay buffer, its statistics and where it came from."""

    buffer: TensorDictReplayBuffer
    stats: DatasetStats
    env: str
    level: str
    source: str
    dataset_id: str
    dropped: dict[str, int]
    fingerprint: str = ""  # changes whenever the source data or its loading options change
    content_sha256: str = ""  # SHA-256 of the buffer's files as built (checked on every load)

    @property
    def digest(self) -> str:
        """:attr:`fingerprint` in 16 hex digits: runs with different digests saw different data (or loading
        options); equal digests mean the same source bytes where the source is a file or folder. The rows a
        run reads are those bytes' rows: the buffer's files are checked against the SHA-256s written when
        it was built (:attr:`content_sha256`) on every load."""
        return hashlib.sha1(self.fingerprint.encode()).hexdigest()[:16]

    @property
    def data(self) -> TensorDict:
        """The memory-mapped transitions (all rows of the buffer)."""
        return self.buffer.storage._storage

    def __len__(self) -> int:
        return len(self.buffer)


def _source_files(path: Path) -> list[Path]:
    return [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())


def _stat_signature(path: Path, files: list[Path]) -> str:
    """Cheap: names, sizes and modification times of the source's files."""
    h = hashlib.sha1()
    for f in files:
        st = f.stat()
        h.update(f"{f.relative_to(path.parent)}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()


def _fingerprint(path: Path, memo: Path | None = None) -> str:
    """Digest of the source's content (file names relative to it, and bytes).

    A dataset regenerated byte for byte, or copied to another machine, keeps its fingerprint, so
    its buffer and every S-MDP trained on it stay cached. Hashing reads the files once (about a
    second per GB); ``memo`` (a JSON file) remembers the digest under the files' names, sizes and
    modification times, so an untouched source is not read again.
    """
    files = _source_files(path)
    signature = _stat_signature(path, files)
    if memo is not None and memo.is_file():
        try:
            saved = json.loads(memo.read_text())
            if saved.get("signature") == signature:
                return saved["digest"]
        except (ValueError, KeyError):  # a torn memo: recompute
            pass
    h = hashlib.sha1()
    for f in files:
        h.update(f"{f.relative_to(path)}:{f.stat().st_size}:".encode() if path.is_dir() else b"file:")
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 22), b""):
                h.update(block)
    digest = h.hexdigest()
    if memo is not None:
        atomic_write_text(json.dumps({"signature": signature, "digest": digest}), memo)
    return digest


def _episode_stats(td: TensorDict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    ep = td["episode"]
    _, inverse, counts = torch.unique_consecutive(ep, return_inverse=True, return_counts=True)
    returns = torch.zeros(len(counts), dtype=torch.float64)
    returns.index_add_(0, inverse, td["next", "reward"].squeeze(-1).double())
    first = torch.cumsum(counts, 0) - counts
    return returns, counts, td["observation"][first]


def _nonfinite_rows(td: TensorDict) -> torch.Tensor:
    bad = torch.zeros(td.shape[0], dtype=torch.bool)
    for key, val in td.items(include_nested=True, leaves_only=True):
        if val.is_floating_point():
            bad |= ~torch.isfinite(val.reshape(td.shape[0], -1)).all(-1)
    return bad


@dataclasses.dataclass
class _Source:
    dataset_id: str
    path: Path | None  # file or folder whose changes invalidate the cache
    read: callable  # -> TensorDict in TorchRL's layout with ``real_next``
    ref_scores: tuple[float, float]
    ref_source: str


def _check_env_spec(env: str, dataset_id: str, meta: dict) -> None:
    """Refuses a Minari dataset recorded on another env (its ``env_spec`` id), which the dims alone cannot
    tell for walker2d and halfcheetah (both 17 and 6)."""
    try:
        recorded = json.loads(meta.get("env_spec") or "{}").get("id")
    except (TypeError, ValueError):
        return
    if recorded and recorded != gym_id(env):
        mine = [name for name in ENVS if ENVS[name] == recorded]
        raise OfflineDataError(f"Minari dataset {dataset_id!r} was recorded on {recorded}, not {gym_id(env)}"
                               + (f": use env={mine[0]}" if mine else ""))


def _reference_scores(env: str, dataset_id: str, ref) -> tuple[tuple[float, float], str]:
    """A Minari dataset's ``(ref_min_score, ref_max_score)``, or D4RL's for ``env`` with a warning when the
    metadata has none (``ref_source`` then says ``"d4rl (dataset has no reference scores)"``)."""
    if None not in ref:
        return (float(ref[0]), float(ref[1])), "minari metadata"
    log.warning("Minari dataset %s has no ref_min_score/ref_max_score: normalised scores use D4RL's %s reference "
                "returns %s", dataset_id, env, D4RL_REF_SCORES[env])
    return D4RL_REF_SCORES[env], "d4rl (dataset has no reference scores)"


def _all_real(td: TensorDict) -> TensorDict:
    td["real_next"] = torch.ones(td.shape[0], dtype=torch.bool)
    return td


def _resolve(env, level, source, dataset_id, path, seed, num_steps, root, generate, snapshot_dir,
             progress) -> _Source:
    """Finds (generating or downloading if needed) the source, without reading its rows."""
    if source == "generated":
        folder = generate_dataset(env, level, seed, num_steps, root, snapshot_dir=snapshot_dir,
                                  progress=progress) if generate \
            else _existing_generated(env, level, seed, num_steps, root)
        try:
            meta = json.loads((folder / "data" / "metadata.json").read_text())
        except (OSError, ValueError) as err:  # a damaged generated dataset: it is deterministic, so regenerate
            if not generate:
                raise OfflineDataError(f"generated dataset {folder} is damaged ({err}); regenerate it with "
                                       f"generate=True") from err
            log.warning("generated dataset %s is damaged (%s): regenerating it", folder, err)
            folder = generate_dataset(env, level, seed, num_steps, root, snapshot_dir=snapshot_dir,
                                      progress=progress, overwrite=True)
            meta = json.loads((folder / "data" / "metadata.json").read_text())
        return _Source(meta["dataset_id"], folder, lambda: _all_real(read_minari_dataset(folder)),
                       (meta["ref_min_score"], meta["ref_max_score"]), "minari metadata")
    if source == "minari":
        dataset_id = dataset_id or f"mujoco/{env}/{level}-v0"
        local = minari_dataset_path(dataset_id, data_root(root) / "minari")
        if (local / "data" / "metadata.json").is_file():  # the project's local Minari root first
            try:
                meta = json.loads((local / "data" / "metadata.json").read_text())
            except ValueError as err:
                raise OfflineDataError(f"Minari dataset {dataset_id!r} at {local} has a damaged "
                                       f"data/metadata.json ({err}); restore or delete the dataset") from err
            ref = (meta.get("ref_min_score"), meta.get("ref_max_score"))
            _check_env_spec(env, dataset_id, meta)
            ref, ref_source = _reference_scores(env, dataset_id, ref)
            return _Source(dataset_id, local, lambda: _all_real(read_minari_dataset(local)), ref, ref_source)
        import minari

        own = os.environ.get("MINARI_DATASETS_PATH") or str(data_root(root) / "minari")
        try:  # the user's Minari root if set, else ours: nothing is written under ~/.minari
            with _minari_root(Path(own)):
                ds = minari.load_dataset(dataset_id, download=True)
        except Exception as err:  # noqa: BLE001 - network, unknown id
            raise OfflineDataError(f"Minari dataset {dataset_id!r} is in neither local Minari root ({local.parent.parent}"
                                   f", {own}) and could not be fetched ({type(err).__name__}: {err}); download it "
                                   f"where there is network (minari download {dataset_id}) and copy it under "
                                   f"{data_root(root) / 'minari'}") from err
        meta = ds.storage.metadata
        _check_env_spec(env, dataset_id, {"env_spec": json.dumps({"id": ds.spec.env_spec.id})}
                        if getattr(getattr(ds, "spec", None), "env_spec", None) is not None else {})
        ref = (meta.get("ref_min_score"), meta.get("ref_max_score"))
        ref, ref_source = _reference_scores(env, dataset_id, ref)
        return _Source(dataset_id, Path(ds.storage.data_path),
                       lambda: _all_real(episodes_to_tensordict(ds.iterate_episodes())), ref, ref_source)
    if path is not None:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"D4RL file not found: {path}")
        return _Source(dataset_id or path.stem, path, lambda: read_d4rl_hdf5(path),
                       D4RL_REF_SCORES[env], "d4rl")
    dataset_id = dataset_id or f"{env}-{level}-v2"
    d4rl_root = data_root(root) / "d4rl"
    return _Source(dataset_id, d4rl_root / dataset_id, lambda: load_d4rl_replay(dataset_id, root=d4rl_root),
                   D4RL_REF_SCORES[env], "d4rl")


def _existing_generated(env, level, seed, num_steps, root):
    from torchrl_bies.data.generate import generated_dataset_path

    folder = generated_dataset_path(env, level, seed, num_steps, root)
    if not (folder / "data" / "metadata.json").is_file():
        raise FileNotFoundError(f"generated dataset {folder} does not exist; call with generate=True "
                                f"or run `python examples/generate_datasets.py --env {env} --level {level}`")
    return folder


def load_offline_data(env: str, level: str = "medium", source: str = "generated", *,
                      dataset_id: str | None = None, path: str | os.PathLike | None = None,
                      seed: int = 0, num_steps: int = DEFAULT_STEPS, root: str | os.PathLike | None = None,
                      batch_size: int = 256, nonfinite: str = "raise", actions: str = "warn", generate: bool = True,
                      snapshot_dir: str | os.PathLike | None = None, progress: bool = True) -> OfflineData:
    """Loads an offline dataset into a TorchRL replay buffer, with its statistics.

    Args:
        env: ``hopper``, ``halfcheetah`` or ``walker2d``.
        level: ``random``, ``medium``, ``medium-replay``, ``expert``, ``medium-expert``, ``mixed``.
        source: ``generated`` (default), ``minari`` or ``d4rl``.

    Keyword Args:
        dataset_id: Minari or D4RL id, overriding the default built from ``env`` and ``level``.
        path: a local D4RL HDF5 file (``source="d4rl"``).
        seed: generation seed (``generated``).
        num_steps: transitions per base level (``generated``).
        root: data root (default ``$TORCHRL_BIES_DATA`` or the user cache).
        batch_size: the buffer's default sample size.
        nonfinite: ``raise`` (default) refuses rows with NaN/inf, ``drop`` drops them.
        actions: rows whose action is outside the env's bounds: ``warn`` (default; says how many),
            ``clip`` (clips them) or ``raise`` (refuses the dataset).
        generate: generate a missing ``generated`` dataset (else raise).
        snapshot_dir: behaviour snapshots for ``generated`` (default: those shipped in the package).
        progress: show progress bars.

    Raises:
        ValueError: unknown env, level, source or ``nonfinite`` mode (the message names the choices).
        FileNotFoundError: a missing file.
        OfflineDataError: a corrupt, inconsistent, non-finite or empty dataset.
    """
    args = dict(dataset_id=dataset_id, path=path, seed=seed, num_steps=num_steps, root=root, batch_size=batch_size,
                nonfinite=nonfinite, actions=actions, generate=generate, snapshot_dir=snapshot_dir, progress=progress)
    try:
        return _load_offline_data(env, level, source, **args)
    except _SourceDamaged as err:
        if source != "generated" or not generate:
            raise
        # generation is deterministic: the same rows again (and the same fingerprint, so S-MDPs stay cached)
        log.warning("%s: regenerating it", str(err).split(": restore it")[0])
        generate_dataset(env, level, seed, num_steps, root, snapshot_dir=snapshot_dir, progress=progress,
                         overwrite=True)
        return _load_offline_data(env, level, source, **args)


def _load_offline_data(env, level, source, *, dataset_id, path, seed, num_steps, root, batch_size, nonfinite, actions,
                       generate, snapshot_dir, progress) -> OfflineData:
    check_env(env)
    check_level(level)
    if source not in SOURCES:
        raise ValueError(f"unknown source {source!r}; valid choices: {', '.join(SOURCES)}")
    if nonfinite not in NONFINITE:
        raise ValueError(f"unknown nonfinite mode {nonfinite!r}; valid choices: {', '.join(NONFINITE)}")
    if actions not in ACTIONS_OUT_OF_BOUNDS:
        raise ValueError(f"unknown actions_out_of_bounds mode {actions!r}; valid choices: "
                         f"{', '.join(ACTIONS_OUT_OF_BOUNDS)}")
    src = _resolve(env, level, source, dataset_id, path, seed, num_steps, root, generate, snapshot_dir,
                   progress)
    folder = data_root(root) / "buffers" / source / src.dataset_id.replace("/", "__")
    remove_abandoned_builds(folder.parent)  # a killed build's <name>.tmp-<hex> (≈117 MB per 1M rows)
    memo = folder.with_name(folder.name + ".source-digest.json")
    fingerprint = json.dumps({"source": _fingerprint(src.path, memo) if src.path and src.path.exists()
                              else src.dataset_id,
                              "nonfinite": nonfinite})
    cached = _built_as(folder, fingerprint)
    loaded = _load_cached(folder, nonfinite) if cached else None
    if loaded is not None:
        mapped, extra = loaded
    else:
        with file_lock(folder):  # a second process needing the same buffer waits, then loads it
            # checked again only if another process rebuilt it meanwhile (a damaged one is warned about once)
            again = _built_as(folder, fingerprint)
            loaded = _load_cached(folder, nonfinite) if again and again != cached else None
            mapped, extra = loaded if loaded is not None else _build(src, nonfinite, folder, fingerprint)
    # before anything is trained on it: a dataset of another env fails here, not in a torch expand error
    try:
        check_dims(env, mapped["observation"].shape[-1], mapped["action"].shape[-1], f"dataset {src.dataset_id}")
    except ValueError as err:
        raise OfflineDataError(str(err)) from None
    mapped = _check_action_bounds(mapped, env, actions, src.dataset_id)
    if mapped.shape[0] < 2:  # the variance of one row is NaN, not an overflow
        raise OfflineDataError(f"dataset {src.dataset_id} has {mapped.shape[0]} usable row: its state variance needs "
                               f"at least 2 (a generated dataset: raise num_steps, data.num_steps= in a run)")
    for name in ("obs_mean", "obs_var"):
        if not torch.isfinite(extra[name]).all():
            raise OfflineDataError(f"dataset {src.dataset_id}: its observation {name.split('_')[1]} is not finite "
                                   f"(values beyond float32's range, e.g. 1e30 squared): the dataset is unusable")
    buffer = TensorDictReplayBuffer(storage=TensorStorage(mapped), sampler=RandomSampler(),
                                    batch_size=batch_size)
    stats = DatasetStats(
        obs_mean=extra["obs_mean"], obs_var=extra["obs_var"], init_states=extra["init_states"],
        episode_returns=extra["episode_returns"], episode_lengths=extra["episode_lengths"],
        ref_scores=(float(src.ref_scores[0]), float(src.ref_scores[1])), ref_source=src.ref_source,
        num_transitions=mapped.shape[0], num_episodes=len(extra["episode_lengths"]),
    )
    dropped = {k: int(v) for k, v in extra["dropped"].items()}
    return OfflineData(buffer=buffer, stats=stats, env=env, level=level, source=source,
                       dataset_id=src.dataset_id, dropped=dropped, fingerprint=fingerprint,
                       content_sha256=_content_sha256(folder))


#: dtypes a buffer's arrays may have (anything else in a manifest is not ours)
_DTYPES = {str(d): d for d in (torch.float32, torch.float64, torch.int64, torch.int32, torch.bool, torch.uint8)}
_FORMAT = 2  # manifest.json with sizes, SHA-256s and the arrays' layout (1: sizes only)


def _manifest(folder: Path, rows: TensorDict) -> dict:
    """What a built buffer holds: every file under ``rows/`` and ``stats.pt`` with its size and SHA-256,
    and every array with its dtype and shape (enough to map it without ``meta.json``)."""
    files = [f for f in sorted((folder / "rows").rglob("*")) if f.is_file()] + [folder / "stats.pt"]
    arrays = {"/".join(key if isinstance(key, tuple) else (key,)): {"dtype": str(val.dtype), "shape": list(val.shape)}
              for key, val in rows.items(include_nested=True, leaves_only=True)}
    return {"format": _FORMAT, "rows": list(rows.shape),
            "files": {str(f.relative_to(folder)): {"size": f.stat().st_size, "sha256": file_sha256(f)} for f in files},
            "arrays": arrays}


def _content_sha256(folder: Path) -> str:
    """One SHA-256 for the buffer's rows: over its manifest's digests of ``rows/`` (``stats.pt`` follows from
    the rows, and ``torch.save`` writes a random id into every file)."""
    try:
        files = json.loads((folder / "manifest.json").read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return ""
    return bytes_sha256("".join(f"{name}:{files[name]['sha256']}\n" for name in sorted(files)
                                if name.startswith("rows/")).encode())


class _Damaged(ValueError):
    """A cached buffer to rebuild from its source (the message says why)."""


def _map_rows(folder: Path, manifest: dict) -> TensorDict:
    """The buffer's rows, each array memory-mapped from its ``.memmap`` file with the manifest's dtype and
    shape: nothing is unpickled (``TensorDict.load_memmap`` would unpickle what ``meta.json`` points at)."""
    rows = TensorDict({}, batch_size=manifest["rows"])
    for name, spec in manifest["arrays"].items():
        parts = name.split("/")
        dtype = _DTYPES.get(spec.get("dtype"))
        shape = spec.get("shape")
        if dtype is None or not all(p.isidentifier() for p in parts) or not isinstance(shape, list) \
                or f"rows/{name}.memmap" not in manifest["files"]:
            raise _Damaged(f"its manifest lists an array this project does not write ({name!r}, {spec})")
        rows.set(tuple(parts), MemoryMappedTensor.from_filename(folder / "rows" / f"{name}.memmap", dtype,
                                                                torch.Size(shape)))
    return rows


def _built_as(folder: Path, fingerprint: str):
    """When the cache in ``folder`` was built from ``fingerprint``'s source: its manifest's stamp, or ``None``."""
    try:
        if (folder / "fingerprint.txt").read_text() == fingerprint:
            return (folder / "manifest.json").stat().st_mtime_ns
    except OSError:
        pass
    return None


def _load_cached(folder: Path, nonfinite: str):
    """The cached buffer and its statistics, or ``None`` (with a warning) when the cache is damaged: files
    of another size or content than when written (a truncated memmap would otherwise be zero-filled back to
    size on load, for good), unreadable statistics, or non-finite rows where the build refused them.

    Raises:
        OfflineDataError: ``rows/`` holds a file the build did not write (a planted pickle, say); nothing
            of the folder is read.
    """
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
        if not isinstance(manifest, dict) or manifest.get("format") != _FORMAT:
            raise _Damaged("it was built before buffers carried content digests")
        listed = manifest["files"]
        present = {str(f.relative_to(folder)) for f in (folder / "rows").rglob("*") if f.is_file()}
        planted = sorted(present - set(listed))
        if planted:
            raise OfflineDataError(f"the buffer cache {folder} holds files its build did not write "
                                   f"({', '.join(planted[:3])}); none of it was loaded: delete {folder} to rebuild it")
        for name, entry in listed.items():
            f = folder / name
            if not f.is_file() or f.stat().st_size != entry["size"]:
                raise _Damaged("its files are not the size they were written with")
        for name, entry in listed.items():
            if file_sha256(folder / name) != entry["sha256"]:
                raise _Damaged(f"{name} differs from the SHA-256 it was built with")
        extra = torch.load(folder / "stats.pt", weights_only=True)
        mapped = _map_rows(folder, manifest)
        if nonfinite == "raise" and _nonfinite_rows(mapped).any():
            raise _Damaged("it holds NaN/inf rows")
    except (OSError, ValueError, RuntimeError, KeyError, TypeError, pickle.UnpicklingError) as err:
        if isinstance(err, OfflineDataError):
            raise
        log.warning("the buffer cache %s is damaged (%s): rebuilding it from its source", folder,
                    str(err).splitlines()[0] if str(err) else type(err).__name__)
        return None
    return mapped, extra


#: what to do with dataset actions outside the env's action bounds
ACTIONS_OUT_OF_BOUNDS = ("warn", "clip", "raise")


def _check_action_bounds(rows: TensorDict, env: str, mode: str, dataset_id: str) -> TensorDict:
    """Warns with the fraction of rows whose action leaves the bounds (``warn``), clips them (``clip``: an
    in-memory copy of the rows, the cache on disk keeps the data as read), or refuses the dataset
    (``raise``); returns the rows to use."""
    action = rows["action"]
    low, high = (torch.tensor(b, dtype=action.dtype) for b in action_bounds(env))
    outside = ((action < low) | (action > high)).any(-1)
    n = int(outside.sum())
    if n == 0:
        return rows
    what = f"dataset {dataset_id}: {n} of {action.shape[0]} rows ({100 * n / action.shape[0]:.2f} %) have actions " \
           f"outside {env}'s bounds"
    if mode == "raise":
        raise OfflineDataError(f"{what}; pass actions_out_of_bounds=clip to clip them, or warn to keep them")
    if mode == "clip":
        rows = rows.to_tensordict()
        rows.set("action", torch.minimum(torch.maximum(action, low), high))
        log.warning("%s: clipped", what)
    else:
        log.warning("%s (kept; actions_out_of_bounds=clip clips them, raise refuses the dataset)", what)
    return rows


class _SourceDamaged(OfflineDataError):
    """A source file that cannot be read (a truncated HDF5, say)."""


def _build(src: _Source, nonfinite: str, folder: Path, fingerprint: str):
    """Reads, validates and memory-maps a source; writes the cache atomically."""
    try:
        td = src.read()
    except (OSError, KeyError, OfflineDataError) as err:  # h5py: "truncated file: eof = …", a missing dataset
        if isinstance(err, OfflineDataError) and not isinstance(err.__cause__, (OSError, KeyError)):
            raise  # a readable file the reader refuses: its own message
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise _SourceDamaged(f"dataset {src.dataset_id} at {src.path} is damaged ({first}): restore it, or delete "
                             f"it to download or generate it again") from None
    ds_id = src.dataset_id
    if td.shape[0] == 0:
        raise OfflineDataError(f"dataset {ds_id} is empty")
    returns, lengths, init_states = _episode_stats(td)
    dropped = {"not_real_next": int((~td["real_next"]).sum()), "nonfinite": 0}
    bad = _nonfinite_rows(td)
    if bad.any():
        if nonfinite == "raise":
            raise OfflineDataError(f"dataset {ds_id}: {int(bad.sum())} of {td.shape[0]} rows contain "
                                   f"NaN/inf; drop them with data.nonfinite=drop (nonfinite='drop' in "
                                   f"load_offline_data)")
        dropped["nonfinite"] = int(bad.sum())
    td = td[td["real_next"] & ~bad].exclude("real_next")
    if td.shape[0] == 0:
        raise OfflineDataError(f"dataset {ds_id}: no rows left after dropping {dropped}")
    init_states = init_states[torch.isfinite(init_states).all(-1)]
    obs = td["observation"].double()
    extra = {"obs_mean": obs.mean(0).float(), "obs_var": obs.var(0).float(), "init_states": init_states,
             "episode_returns": returns, "episode_lengths": lengths,
             "dropped": {k: torch.tensor(v) for k, v in dropped.items()}}
    # a killed build leaves this folder; the next load removes it (remove_abandoned_builds: its lock is free)
    tmp = folder.with_name(folder.name + f".tmp-{uuid.uuid4().hex[:8]}")
    td = td.contiguous()
    check_free_space(folder.parent, int(1.1 * td.bytes()) + (1 << 20), f"the buffer of {ds_id}")
    tmp.mkdir(parents=True)
    td.memmap_(prefix=tmp / "rows")
    torch.save(extra, tmp / "stats.pt")
    manifest = _manifest(tmp, td)
    (tmp / "manifest.json").write_text(json.dumps(manifest))
    (tmp / "fingerprint.txt").write_text(fingerprint)
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
    return _map_rows(folder, manifest), extra
