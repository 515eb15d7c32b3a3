"""D4RL-protocol datasets generated from the shipped behaviour snapshots, as Minari datasets.

Levels (per env):

- ``random``: uniform actions, ``num_steps`` (1M) transitions;
- ``medium``: the medium snapshot (first at ~1/3 of the expert's return), 1M;
- ``expert``: the final snapshot, 1M;
- ``medium-replay``: the behaviour learner's own history up to medium, in whole episodes
  in the learner's order: one simulator, each episode played to its end by the snapshot
  of the segment its first frame falls in (uniform actions for the warm-up), episodes
  started until the segments' recorded frames are reached (the last one runs over by
  less than one episode; see :func:`~torchrl_bies.behavior.collect.collect_history`);
- ``medium-expert``: medium + expert (2M); ``mixed``: random + medium + expert
  (3M, the paper's definition). Composite levels reuse their generated parts.

Every episode is whole: it ends by termination or at the 1000-step time limit (the only
place ``truncations`` is set); ``random``, ``medium`` and ``expert`` collect whole episodes in
:data:`SHARDS` parts until each part holds its share of ``num_steps``, so a level holds
slightly more than ``num_steps`` (less than one episode more per part). Policies act
stochastically (their TanhNormal is sampled), as during training, with the same bits on
every CPU and thread count (:mod:`torchrl_bies.behavior.exact`).

Datasets go to ``<data root>/minari/torchrl_bies/<env>/<level>[-seed<k>]-v1`` and are
written atomically. A dataset that exists is not generated again. ``-v0`` was the first
edition (episodes cut at shard and segment ends, float32 torch kernels whose bits
depended on the CPU); its ids, S-MDPs and results stay as they were.

Example:
    >>> path = generate_dataset("hopper", "random", num_steps=2000, root="/tmp/tb_doc")  # doctest: +SKIP
"""
from __future__ import annotations

import logging
from pathlib import Path

import torch

from torchrl_bies.policies.actor import load_snapshot
from torchrl_bies.behavior.snapshots import read_package_index
from torchrl_bies.behavior.collect import PolicyBehavior, RandomBehavior, collect_history, collect_sharded
from torchrl_bies.data.minari_io import minari_dataset_path, read_minari_dataset, write_minari_dataset
from torchrl_bies.tasks import COMPOSITE_LEVELS, D4RL_REF_SCORES, check_env, check_level
from torchrl_bies.checkpoint import file_lock
from torchrl_bies.data.root import data_root

__all__ = ["generate_dataset", "generated_dataset_id", "generated_dataset_path", "DEFAULT_STEPS", "DATASET_VERSION"]

log = logging.getLogger(__name__)

#: transitions per base level, as D4RL (at least: episodes are whole)
DEFAULT_STEPS = 1_000_000
#: the generated datasets' edition, the ``-vN`` of their ids: 0 cut episodes and drew CPU-dependent bits
DATASET_VERSION = 1
#: independent parts a base level is collected in (the data depend on it, not on the worker count)
SHARDS = 2
#: fixed seed offsets per level, so that levels never share episode seeds
_LEVEL_SEED = {"random": 0, "medium": 1, "expert": 2, "medium-replay": 3}


def generated_dataset_id(env: str, level: str, seed: int = 0, num_steps: int = DEFAULT_STEPS) -> str:
    """Minari id of a generated dataset; non-default seed or size is part of the name."""
    name = level
    if seed:
        name += f"-seed{seed}"
    if num_steps != DEFAULT_STEPS:
        name += f"-n{num_steps}"
    return f"torchrl_bies/{check_env(env)}/{check_level(level)}{name[len(level):]}-v{DATASET_VERSION}"


def generated_dataset_path(env: str, level: str, seed: int = 0, num_steps: int = DEFAULT_STEPS,
                           root: str | Path | None = None) -> Path:
    """Folder of a generated dataset under the data root."""
    return minari_dataset_path(generated_dataset_id(env, level, seed, num_steps),
                               data_root(root) / "minari")


def _is_complete(path: Path) -> bool:
    return (path / "data" / "metadata.json").is_file()


def _episodes_of(env, level, seed, num_steps, num_envs, snapshot_dir, progress, workers):
    level_seed = seed * 10 + _LEVEL_SEED[level]
    kw = dict(num_envs=num_envs, shards=SHARDS, workers=workers, progress=progress)
    if level == "random":
        return collect_sharded(env, RandomBehavior(), num_steps, level_seed, desc=f"{env}-{level}", **kw)
    index, folder = read_package_index(env, snapshot_dir)
    if level in ("medium", "expert"):
        actor, _ = load_snapshot(folder / index[level]["file"])
        return collect_sharded(env, PolicyBehavior(actor, name=level), num_steps, level_seed,
                               desc=f"{env}-{level}", **kw)
    # medium-replay: the learner's own history up to medium in whole episodes, scaled to num_steps if smaller
    segments = index["replay_segments"]
    total = sum(s["frames"] for s in segments)
    scale = min(1.0, num_steps / total)
    history = []
    for seg in segments:
        if seg["policy"] == "random":
            behavior = RandomBehavior()
        else:
            actor, _ = load_snapshot(folder / seg["policy"])
            behavior = PolicyBehavior(actor, name=seg["policy"])
        history.append((behavior, max(1, round(seg["frames"] * scale))))
    return collect_history(env, history, level_seed, progress=progress, desc=f"{env}-{level}")


def generate_dataset(env: str, level: str, seed: int = 0, num_steps: int = DEFAULT_STEPS,
                     root: str | Path | None = None, num_envs: int = 32,
                     snapshot_dir: str | Path | None = None, overwrite: bool = False,
                     progress: bool = True, workers: int | None = None) -> Path:
    """Generates (or finds) a dataset and returns its Minari folder.

    Args:
        env: ``hopper``, ``halfcheetah`` or ``walker2d``.
        level: one of :data:`~torchrl_bies.tasks.LEVELS`.
        seed: generation seed; the same seed gives the same dataset.
        num_steps: transitions per base level, at least (composites sum their parts): episodes are
            whole, so a level runs over by less than one episode per shard; ``medium-replay`` keeps its
            recorded size (and runs over it by less than one episode), or is scaled down to ``num_steps``.
        root: data root (default :func:`~torchrl_bies.data.root.data_root`).
        num_envs: simulators stepped side by side (speed only: the data do not depend on it).
        snapshot_dir: behaviour snapshots to use (default: those shipped in the package).
        overwrite: regenerate even if the dataset exists.
        progress: show progress bars.
        workers: processes collecting the shards in parallel (default: one per CPU, at most ``SHARDS``).
    """
    check_env(env)
    check_level(level)
    path = generated_dataset_path(env, level, seed, num_steps, root)
    if _is_complete(path) and not overwrite:
        return path
    with file_lock(path):  # a second process needing it waits, then finds it
        if _is_complete(path) and not overwrite:
            return path
        return _generate(env, level, seed, num_steps, root, num_envs, snapshot_dir, progress, workers, path)


def _generate(env, level, seed, num_steps, root, num_envs, snapshot_dir, progress, workers, path) -> Path:
    if level in COMPOSITE_LEVELS:
        parts = [generate_dataset(env, part, seed, num_steps, root, num_envs, snapshot_dir,
                                  progress=progress, workers=workers) for part in COMPOSITE_LEVELS[level]]
        episodes = []
        for part in parts:
            td = read_minari_dataset(part)
            episodes.extend(_tensordict_episodes(td))
        description = f"{level} = " + " + ".join(COMPOSITE_LEVELS[level])
    else:
        episodes = _episodes_of(env, level, seed, num_steps, num_envs, snapshot_dir, progress, workers)
        description = f"{env} {level}: D4RL protocol on Gymnasium MuJoCo v5, generated by torchrl_bies"
    log.info("writing %s (%d episodes)", path, len(episodes))
    return write_minari_dataset(generated_dataset_id(env, level, seed, num_steps), episodes,
                                data_root(root) / "minari", env, D4RL_REF_SCORES[env], description)


def _tensordict_episodes(td):
    """Splits a flat transition TensorDict back into Minari-style episodes."""
    ep = td["episode"]
    bounds = (torch.nonzero(ep[1:] != ep[:-1]).squeeze(-1) + 1).tolist()
    for s, e in zip([0, *bounds], [*bounds, len(ep)]):
        part = td[s:e]
        yield {"observations": torch.cat([part["observation"], part["next", "observation"][-1:]]).numpy(),
               "actions": part["action"].numpy(),
               "rewards": part["next", "reward"].squeeze(-1).numpy(),
               "terminations": part["next", "terminated"].squeeze(-1).numpy(),
               "truncations": part["next", "truncated"].squeeze(-1).numpy(),
               "seed": None}
