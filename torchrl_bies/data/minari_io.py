"""Minari datasets in and out, without TorchRL's ``MinariExperienceReplay``.

TorchRL 0.14.1's ``MinariExperienceReplay(load_from_local_minari=True)``
stores all-zero data (DESIGN.md §3), so the project reads Minari episodes with
``minari`` itself and builds TorchRL's layout here:
``observation, action, ("next", observation|reward|terminated|truncated|done), episode``.
Minari stores ``T + 1`` observations per episode, so every row's next
observation is real.

Writing goes through ``minari.create_dataset_from_buffers`` into a temporary
folder that is renamed into place at the end: a killed write leaves no
dataset behind that a later load could pick up.

Example:
    >>> import numpy as np, tempfile
    >>> ep = {"observations": np.zeros((3, 11), np.float32), "actions": np.zeros((2, 3), np.float32),
    ...       "rewards": np.ones(2, np.float32), "terminations": np.array([False, True]),
    ...       "truncations": np.array([False, False]), "seed": 0}
    >>> root = tempfile.mkdtemp()
    >>> path = write_minari_dataset("doc/hopper-test-v0", [ep], root, env="hopper", ref_scores=(0.0, 1.0))
    >>> td = read_minari_dataset(path)
    >>> td["next", "reward"].sum().item(), td.batch_size
    (2.0, torch.Size([2]))
"""
from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from pathlib import Path

import minari
import numpy as np
import torch
from minari.data_collector import EpisodeBuffer
from tensordict import TensorDict

from torchrl_bies.data.errors import OfflineDataError
from torchrl_bies.checkpoint import remove_stale_temporaries
from torchrl_bies.tasks import gym_id, gym_make, mujoco_warnings

__all__ = ["write_minari_dataset", "read_minari_dataset", "minari_dataset_path", "episodes_to_tensordict"]


@contextlib.contextmanager
def _minari_root(path: Path):
    """Points Minari at ``path`` for the duration (Minari reads the variable at each call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def minari_dataset_path(dataset_id: str, root: str | Path) -> Path:
    """Folder of a Minari dataset under a Minari root (``<root>/<namespace>/<name>-vN``)."""
    return Path(root) / dataset_id


def write_minari_dataset(dataset_id: str, episodes: list[dict], root: str | Path, env: str,
                         ref_scores: tuple[float, float], description: str = "",
                         algorithm_name: str = "torchrl_bies") -> Path:
    """Writes episodes (``collect_episodes`` layout) as a Minari dataset, atomically.

    Args:
        dataset_id: Minari id, ``namespace/name-vN``.
        episodes: dicts with ``observations`` (T+1), ``actions``, ``rewards``,
            ``terminations``, ``truncations`` (T) and optionally ``seed``.
        root: the Minari root the dataset goes under.
        env: short env name (its Gymnasium id is recorded as the dataset's env).
        ref_scores: ``(ref_min_score, ref_max_score)`` stored in the metadata.
        description: free text stored in the metadata.
        algorithm_name: stored in the metadata.

    Returns:
        The dataset folder.
    """
    if not episodes:
        raise ValueError(f"refusing to write {dataset_id}: no episodes")
    root = Path(root)
    final = minari_dataset_path(dataset_id, root)
    remove_stale_temporaries(root)  # what a killed generation left behind
    tmp_root = root / f".tmp-{os.getpid()}-{uuid.uuid4().hex}"
    buffers = [
        EpisodeBuffer(id=i, seed=ep.get("seed"), observations=ep["observations"],
                      actions=ep["actions"], rewards=ep["rewards"],
                      terminations=ep["terminations"], truncations=ep["truncations"], infos={})
        for i, ep in enumerate(episodes)
    ]
    gym_env = gym_make(env)
    try:
        with _minari_root(tmp_root), mujoco_warnings():  # Minari makes the env to record its spec
            minari.create_dataset_from_buffers(
                dataset_id=dataset_id, buffer=buffers, env=gym_id(env), eval_env=gym_id(env),
                action_space=gym_env.action_space, observation_space=gym_env.observation_space,
                algorithm_name=algorithm_name, ref_min_score=float(ref_scores[0]),
                ref_max_score=float(ref_scores[1]), description=description or dataset_id,
                author="torchrl_bies", author_email="torchrl_bies@users.noreply.github.com",
                code_permalink="https://github.com/torchrl-bies/torchrl_bies",
            )
        final.parent.mkdir(parents=True, exist_ok=True)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp_root / dataset_id, final)
    finally:
        gym_env.close()
        shutil.rmtree(tmp_root, ignore_errors=True)
    return final


def episodes_to_tensordict(episodes) -> TensorDict:
    """Builds TorchRL's flat transition layout from Minari-style episodes.

    ``episodes`` is an iterable of objects or dicts with ``observations`` (T+1),
    ``actions``, ``rewards``, ``terminations``, ``truncations`` (T).
    """
    cols = {k: [] for k in ("obs", "next_obs", "act", "rew", "term", "trunc", "ep")}
    for i, ep in enumerate(episodes):
        get = ep.__getitem__ if isinstance(ep, dict) else lambda k, ep=ep: getattr(ep, k)
        obs = np.asarray(get("observations"))
        n = len(np.asarray(get("actions")))
        if obs.shape[0] != n + 1:
            raise OfflineDataError(f"episode {i}: {obs.shape[0]} observations for {n} actions (expected {n + 1})")
        cols["obs"].append(obs[:-1])
        cols["next_obs"].append(obs[1:])
        cols["act"].append(np.asarray(get("actions")))
        cols["rew"].append(np.asarray(get("rewards")))
        cols["term"].append(np.asarray(get("terminations")))
        cols["trunc"].append(np.asarray(get("truncations")))
        cols["ep"].append(np.full(n, i, dtype=np.int64))
    if not cols["obs"]:
        raise OfflineDataError("dataset is empty: no episodes")

    def cat(name, dtype):
        return torch.as_tensor(np.concatenate(cols[name]).astype(dtype))

    term = cat("term", bool).unsqueeze(-1)
    trunc = cat("trunc", bool).unsqueeze(-1)
    n = term.shape[0]
    return TensorDict(
        {
            "observation": cat("obs", np.float32),
            "action": cat("act", np.float32).reshape(n, -1),
            "episode": cat("ep", np.int64),
            "next": {
                "observation": cat("next_obs", np.float32),
                "reward": cat("rew", np.float32).unsqueeze(-1),
                "terminated": term,
                "truncated": trunc,
                "done": term | trunc,
            },
        },
        batch_size=[n],
    )


def read_minari_dataset(path: str | Path) -> TensorDict:
    """Reads a local Minari dataset folder (or its ``data`` subfolder) into TorchRL's layout."""
    path = Path(path)
    data = path / "data" if (path / "data").is_dir() else path
    if not (data / "metadata.json").is_file():
        raise FileNotFoundError(f"no Minari dataset at {path} (missing data/metadata.json)")
    try:
        ds = minari.MinariDataset(data)
        episodes = list(ds.iterate_episodes())
    except Exception as err:  # noqa: BLE001 - Minari and h5py raise many types for a bad folder
        raise OfflineDataError(f"corrupt Minari dataset at {path}: {type(err).__name__}: {err}") from err
    return episodes_to_tensordict(episodes)
