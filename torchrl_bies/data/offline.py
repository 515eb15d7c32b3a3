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
source changes.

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
import os
import shutil
import uuid
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import RandomSampler

from torchrl_bies.data.d4rl import OfflineDataError, load_d4rl_replay, read_d4rl_hdf5
from torchrl_bies.data.generate import DEFAULT_STEPS, generate_dataset
from torchrl_bies.data.minari_io import episodes_to_tensordict, read_minari_dataset
from torchrl_bies.data.registry import D4RL_REF_SCORES, check_env, check_level, normalized_score
from torchrl_bies.data.root import data_root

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

    @property
    def data(self) -> TensorDict:
        """The memory-mapped transitions (all rows of the buffer)."""
        return self.buffer.storage._storage

    def __len__(self) -> int:
        return len(self.buffer)


def _fingerprint(path: Path) -> str:
    """Changes whenever a source file or folder is rewritten."""
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    h = hashlib.sha1()
    for f in files:
        st = f.stat()
        h.update(f"{f.relative_to(path.parent)}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()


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
        meta = json.loads((folder / "data" / "metadata.json").read_text())
        return _Source(meta["dataset_id"], folder, lambda: _all_real(read_minari_dataset(folder)),
                       (meta["ref_min_score"], meta["ref_max_score"]), "minari metadata")
    if source == "minari":
        import minari

        dataset_id = dataset_id or f"mujoco/{env}/{level}-v0"
        try:
            ds = minari.load_dataset(dataset_id, download=True)
        except Exception as err:  # noqa: BLE001 - network, unknown id
            raise OfflineDataError(f"could not load Minari dataset {dataset_id!r}: "
                                   f"{type(err).__name__}: {err}") from err
        meta = ds.storage.metadata
        ref = (meta.get("ref_min_score"), meta.get("ref_max_score"))
        ref, ref_source = (D4RL_REF_SCORES[env], "d4rl") if None in ref else (ref, "minari metadata")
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
                      batch_size: int = 256, nonfinite: str = "raise", generate: bool = True,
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
        generate: generate a missing ``generated`` dataset (else raise).
        snapshot_dir: behaviour snapshots for ``generated`` (default: those shipped in the package).
        progress: show progress bars.

    Raises:
        ValueError: unknown env, level, source or ``nonfinite`` mode (the message names the choices).
        FileNotFoundError: a missing file.
        OfflineDataError: a corrupt, inconsistent, non-finite or empty dataset.
    """
    check_env(env)
    check_level(level)
    if source not in SOURCES:
        raise ValueError(f"unknown source {source!r}; valid choices: {', '.join(SOURCES)}")
    if nonfinite not in NONFINITE:
        raise ValueError(f"unknown nonfinite mode {nonfinite!r}; valid choices: {', '.join(NONFINITE)}")
    src = _resolve(env, level, source, dataset_id, path, seed, num_steps, root, generate, snapshot_dir,
                   progress)
    fingerprint = json.dumps({"source": _fingerprint(src.path) if src.path and src.path.exists()
                              else src.dataset_id,
                              "nonfinite": nonfinite})
    folder = data_root(root) / "buffers" / source / src.dataset_id.replace("/", "__")
    cached = (folder / "fingerprint.txt").is_file() and \
        (folder / "fingerprint.txt").read_text() == fingerprint
    if cached:
        mapped = TensorDict.load_memmap(folder / "rows")
        extra = torch.load(folder / "stats.pt", weights_only=True)
    else:
        mapped, extra = _build(src, nonfinite, folder, fingerprint)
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
                       dataset_id=src.dataset_id, dropped=dropped, fingerprint=fingerprint)


def _build(src: _Source, nonfinite: str, folder: Path, fingerprint: str):
    """Reads, validates and memory-maps a source; writes the cache atomically."""
    td = src.read()
    ds_id = src.dataset_id
    if td.shape[0] == 0:
        raise OfflineDataError(f"dataset {ds_id} is empty")
    returns, lengths, init_states = _episode_stats(td)
    dropped = {"not_real_next": int((~td["real_next"]).sum()), "nonfinite": 0}
    bad = _nonfinite_rows(td)
    if bad.any():
        if nonfinite == "raise":
            raise OfflineDataError(f"dataset {ds_id}: {int(bad.sum())} of {td.shape[0]} rows contain "
                                   f"NaN/inf; pass nonfinite='drop' to drop them")
        dropped["nonfinite"] = int(bad.sum())
    td = td[td["real_next"] & ~bad].exclude("real_next")
    if td.shape[0] == 0:
        raise OfflineDataError(f"dataset {ds_id}: no rows left after dropping {dropped}")
    init_states = init_states[torch.isfinite(init_states).all(-1)]
    obs = td["observation"].double()
    extra = {"obs_mean": obs.mean(0).float(), "obs_var": obs.var(0).float(), "init_states": init_states,
             "episode_returns": returns, "episode_lengths": lengths,
             "dropped": {k: torch.tensor(v) for k, v in dropped.items()}}
    tmp = folder.with_name(folder.name + f".tmp-{uuid.uuid4().hex[:8]}")
    tmp.mkdir(parents=True)
    td.contiguous().memmap_(prefix=tmp / "rows")
    torch.save(extra, tmp / "stats.pt")
    (tmp / "fingerprint.txt").write_text(fingerprint)
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(tmp, folder)
    return TensorDict.load_memmap(folder / "rows"), extra
