"""The offline data of a ``data`` config (:func:`make_offline_data`) and the parts a composite level's rows
come from (:func:`composite_parts`)."""
from __future__ import annotations

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_bies.data.errors import OfflineDataError
from torchrl_bies.data.offline import OfflineData, load_offline_data
from torchrl_bies.tasks import COMPOSITE_LEVELS

__all__ = ["make_offline_data", "composite_parts"]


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
