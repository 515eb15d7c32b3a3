"""D4RL datasets: local HDF5 files and TorchRL's ``D4RLExperienceReplay``.

Both end in TorchRL's flat layout with an ``episode`` index and a boolean
``real_next`` per row that says whether ``("next", "observation")`` is a real
observation of the same episode. Rows without one are dropped later by the
loader (:func:`torchrl_bies.data.offline.load_offline_data`), because
dynamics models must not learn from them:

- a file with ``next_observations`` (D4RL v2 MuJoCo): every row is real;
- a file without: ``obs[i + 1]`` is used, which is not real at terminal and
  time-out rows (the next row starts another episode) nor at the last row;
- ``D4RLExperienceReplay`` zeroes ``("next", "observation")`` wherever
  ``("next", "done")`` is true (DESIGN.md §3): those rows are not real.

Example:
    >>> import h5py, numpy as np, tempfile, os
    >>> f = os.path.join(tempfile.mkdtemp(), "tiny.hdf5")
    >>> with h5py.File(f, "w") as h:
    ...     h["observations"] = np.arange(8, dtype=np.float32).reshape(4, 2)
    ...     h["actions"] = np.zeros((4, 1), np.float32); h["rewards"] = np.ones(4, np.float32)
    ...     h["terminals"] = np.array([0, 0, 0, 0], bool); h["timeouts"] = np.array([0, 1, 0, 0], bool)
    >>> td = read_d4rl_hdf5(f)
    >>> td["real_next"].tolist(), td["episode"].tolist()
    ([True, False, True, False], [0, 0, 1, 1])
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_bies.data.errors import OfflineDataError

__all__ = ["read_d4rl_hdf5", "load_d4rl_replay", "D4RL_REQUIRED_KEYS", "OfflineDataError"]

D4RL_REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")


def _episode_index(done: torch.Tensor) -> torch.Tensor:
    """Episode id per row from done flags (a new episode starts after each done row)."""
    starts = torch.zeros_like(done, dtype=torch.int64)
    starts[1:] = done[:-1].to(torch.int64)
    return torch.cumsum(starts, 0)


def _layout(obs, act, rew, next_obs, term, trunc, real_next) -> TensorDict:
    n = obs.shape[0]
    term = term.reshape(n, 1)
    trunc = trunc.reshape(n, 1)
    return TensorDict(
        {
            "observation": obs, "action": act.reshape(n, -1),
            "episode": _episode_index((term | trunc).squeeze(-1)),
            "real_next": real_next,
            "next": {"observation": next_obs, "reward": rew.reshape(n, 1),
                     "terminated": term, "truncated": trunc, "done": term | trunc},
        },
        batch_size=[n],
    )


def read_d4rl_hdf5(path: str | Path) -> TensorDict:
    """Reads a D4RL-layout HDF5 file (``observations, actions, rewards, terminals, timeouts``,
    optional ``next_observations``) into TorchRL's layout with ``real_next`` marks.

    Raises:
        FileNotFoundError: no such file.
        OfflineDataError: not an HDF5 file, missing keys, mismatched lengths, empty.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"D4RL file not found: {path}")
    try:
        h5 = h5py.File(path, "r")
    except OSError as err:
        raise OfflineDataError(f"corrupt or non-HDF5 file {path}: {err}") from err
    with h5:
        missing = [k for k in D4RL_REQUIRED_KEYS if k not in h5]
        if missing:
            raise OfflineDataError(
                f"{path.name} lacks required keys {missing}; a D4RL file needs "
                f"{list(D4RL_REQUIRED_KEYS)} (+ optional next_observations), found {sorted(h5.keys())}")
        keys = list(D4RL_REQUIRED_KEYS) + (["next_observations"] if "next_observations" in h5 else [])
        arrays = {k: np.asarray(h5[k]) for k in keys}
    lengths = {k: len(v) for k, v in arrays.items()}
    if len(set(lengths.values())) != 1:
        raise OfflineDataError(f"{path.name}: mismatched lengths {lengths}")
    n = lengths["observations"]
    if n == 0:
        raise OfflineDataError(f"{path.name}: dataset is empty (0 rows)")

    def t(k, dtype=torch.float32):
        return torch.as_tensor(arrays[k]).to(dtype)

    obs = t("observations")
    term, trunc = t("terminals", torch.bool), t("timeouts", torch.bool)
    if "next_observations" in arrays:
        next_obs = t("next_observations")
        real = torch.ones(n, dtype=torch.bool)
    else:
        next_obs = torch.cat([obs[1:], torch.zeros_like(obs[:1])])
        real = ~(term | trunc)
        real[-1] = False
    return _layout(obs, t("actions"), t("rewards"), next_obs, term, trunc, real)


def load_d4rl_replay(dataset_id: str, root: str | Path | None = None, download: bool = True) -> TensorDict:
    """Loads a D4RL id through TorchRL's ``D4RLExperienceReplay`` (memmap cache under ``root``).

    Rows whose next observation TorchRL zeroed (``("next", "done")``) are marked not real.
    """
    from torchrl.data.datasets import D4RLExperienceReplay

    try:
        rb = D4RLExperienceReplay(dataset_id, batch_size=1, root=None if root is None else str(root),
                                  download=download, direct_download=True, use_truncated_as_done=True)
    except Exception as err:  # noqa: BLE001 - network, unknown id, corrupt cache
        raise OfflineDataError(f"could not load D4RL dataset {dataset_id!r} through "
                               f"D4RLExperienceReplay: {type(err).__name__}: {err}") from err
    src = rb[:len(rb)]
    n = src.shape[0]
    term = src["next", "terminated"].reshape(n).bool()
    trunc = src["next", "truncated"].reshape(n).bool() if ("next", "truncated") in src.keys(True) \
        else torch.zeros(n, dtype=torch.bool)
    real = ~(term | trunc)
    return _layout(src["observation"].float(), src["action"].float(), src["next", "reward"].float(),
                   src["next", "observation"].float(), term, trunc, real)
