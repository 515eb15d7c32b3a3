"""Vectorised, deterministic collection of whole behaviour episodes in Gymnasium MuJoCo v5.

``collect_episodes`` steps ``num_envs`` real environments side by side, asks the
behaviour for all their actions in one batched call, and returns whole episodes
in Minari's layout (``observations`` has one more row than the other fields).
Every episode ends as the environment ends it: by termination, or truncated by
the 1000-step time limit; none is cut to fit a budget. The episodes returned are
the shortest prefix, in episode order, that holds at least ``num_steps``
transitions: the total runs over ``num_steps`` by less than one episode.
``collect_history`` plays a learner's history: one simulator, each episode to its
end by the behaviour of the segment its first step falls in.

Determinism: episode ``k`` is reset with seed ``seed * 1_000_003 + k`` and its
behaviour draws from its own NumPy generator (a separate stream of that seed),
and behaviours compute their actions with the same bits on every CPU
(:mod:`torchrl_bies.behavior.exact`). An episode is therefore a function of its
behaviour and its seed only: neither the number of simulators, the batch it was
stepped in, the worker processes, the thread count nor the CPU's instruction set
changes it.

Example:
    >>> eps = collect_episodes("hopper", RandomBehavior(), num_steps=50, seed=0, num_envs=4)
    >>> sum(len(e["actions"]) for e in eps) >= 50, all(e["terminations"][-1] for e in eps)
    (True, True)
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np
import torch
from tqdm.auto import tqdm

from torchrl_bies.behavior.exact import ExactTanhNormalActor, rounded_affine
from torchrl_bies.tasks import gym_make
from torchrl_bies.runtime import child_threads, show_bars

__all__ = ["RandomBehavior", "PolicyBehavior", "LinearBehavior", "collect_episodes", "collect_sharded",
           "collect_history", "episode_rng", "EPISODE_SEED_STRIDE"]

EPISODE_SEED_STRIDE = 1_000_003
_ACTION_STREAM = 1  # the behaviour's generator is this child of the episode seed; the env's reset uses the seed


def episode_rng(episode_seed: int) -> np.random.Generator:
    """The behaviour's generator of one episode: independent of the env's own (seeded with ``episode_seed``)."""
    return np.random.default_rng(np.random.SeedSequence(episode_seed, spawn_key=(_ACTION_STREAM,)))


class RandomBehavior:
    """Uniform actions within the action bounds (D4RL's and Minari's ``random``)."""

    name = "random"

    def __call__(self, obs: np.ndarray, space: gym.spaces.Box, rngs: list[np.random.Generator]) -> np.ndarray:
        return np.stack([rng.uniform(space.low, space.high) for rng in rngs]).astype(np.float32)


@dataclasses.dataclass
class PolicyBehavior:
    """A behaviour actor (``make_actor``'s TanhNormal MLP) queried in batch, its TanhNormal sampled as in
    training (``deterministic``: its ``tanh(loc)``); evaluated by :class:`ExactTanhNormalActor`, so its
    actions have the same bits on every CPU."""

    actor: torch.nn.Module
    name: str = "policy"
    deterministic: bool = False

    def __post_init__(self):
        self.net = ExactTanhNormalActor.from_actor(self.actor)

    def __call__(self, obs: np.ndarray, space: gym.spaces.Box, rngs: list[np.random.Generator]) -> np.ndarray:
        dim = self.net.act_dim
        eps = np.zeros((len(rngs), dim)) if self.deterministic else np.stack([r.standard_normal(dim) for r in rngs])
        return self.net(obs, eps).clip(space.low, space.high)


@dataclasses.dataclass
class LinearBehavior:
    """A noisy linear policy ``a = clip(W s + b + σ ξ)``, ξ ~ N(0, I) from the episode's generator:
    a behaviour of another kind than the SAC snapshots (no network, isotropic noise). ``W``, ``b`` and the
    observation are used as float32 and ``W s + b`` is rounded exactly (:func:`rounded_affine`)."""

    weight: np.ndarray  # [act_dim, obs_dim]
    bias: np.ndarray  # [act_dim]
    noise_std: float = 0.1
    name: str = "linear"

    def __call__(self, obs: np.ndarray, space: gym.spaces.Box, rngs: list[np.random.Generator]) -> np.ndarray:
        mean = rounded_affine(np.asarray(obs, np.float64).astype(np.float32), self.weight, self.bias)
        noise = self.noise_std * np.stack([r.standard_normal(mean.shape[1]) for r in rngs])
        return (mean.astype(np.float64) + noise).clip(space.low, space.high).astype(np.float32)


def _new_episode(obs: np.ndarray, seed: int) -> dict:
    return {"seed": seed, "observations": [obs], "actions": [], "rewards": [],
            "terminations": [], "truncations": [], "rng": episode_rng(seed)}


def _close(ep: dict) -> dict:
    return {
        "seed": ep["seed"],
        "observations": np.asarray(ep["observations"], dtype=np.float32),
        "actions": np.asarray(ep["actions"], dtype=np.float32),
        "rewards": np.asarray(ep["rewards"], dtype=np.float32),
        "terminations": np.asarray(ep["terminations"], dtype=bool),
        "truncations": np.asarray(ep["truncations"], dtype=bool),
    }


def _step(e: gym.Env, ep: dict, action: np.ndarray) -> bool:
    """Steps one env, records the transition; True when the env ended the episode."""
    o, r, term, trunc, _ = e.step(action)
    ep["actions"].append(action)
    ep["rewards"].append(r)
    ep["terminations"].append(term)
    ep["truncations"].append(trunc)
    ep["observations"].append(o)
    return term or trunc


def collect_episodes(env: str, behavior, num_steps: int, seed: int = 0, num_envs: int = 32,
                     first_episode: int = 0, progress: bool = True, desc: str | None = None,
                     position: int | None = None) -> list[dict]:
    """Collects whole episodes of ``behavior`` in ``env`` until they hold ``num_steps`` transitions.

    Args:
        env: short env name (``hopper``, ``halfcheetah``, ``walker2d``).
        behavior: ``RandomBehavior()``, ``PolicyBehavior(actor)`` or ``LinearBehavior(W, b)``.
        num_steps: transitions to collect at least: the episodes returned are the shortest prefix
            (in episode order) that holds ``num_steps``; its last episode runs to its end.
        seed: base seed (episode resets and each episode's behaviour generator).
        num_envs: environments stepped side by side (speed only: the episodes do not depend on it).
        first_episode: index of the first episode (for seeds continuing across calls).
        progress: show a tqdm bar.
        desc: the bar's label.
        position: the bar's line (for bars of parallel workers).

    Returns:
        Episodes in episode order, each a dict of NumPy arrays in Minari's layout
        plus its reset ``seed``.
    """
    if num_steps <= 0:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    num_envs = min(num_envs, num_steps)
    envs = [gym_make(env) for _ in range(num_envs)]
    space = envs[0].action_space
    slots: list[tuple[int, dict] | None] = [None] * num_envs
    finished: dict[int, dict] = {}
    max_len = envs[0].spec.max_episode_steps or 1000
    finished_steps = 0  # all finished episodes, the prefix's and later ones
    next_episode = first_episode
    prefix, prefix_steps = first_episode, 0  # the finished episodes first_episode..prefix-1 and their size
    bar = tqdm(total=num_steps, disable=not show_bars(progress), desc=desc or f"{env} {behavior.name}",
               unit="step", smoothing=0.05, position=position)

    def fill():
        # Start the next episode while the episodes before it are expected to hold fewer than num_steps
        # (a running one: the mean finished length, or the time limit before any finished). This only
        # saves simulating episodes past the prefix: with nothing running the estimate is exact, so the
        # prefix is always reached, and which episodes it holds does not depend on the rule.
        nonlocal next_episode
        mean_len = finished_steps / len(finished) if finished else max_len
        expected = finished_steps + sum(max(len(slot[1]["actions"]), mean_len) for slot in slots if slot)
        for i, slot in enumerate(slots):
            if slot is None and expected < num_steps:
                ep_seed = seed * EPISODE_SEED_STRIDE + next_episode
                obs0, _ = envs[i].reset(seed=ep_seed)
                slots[i] = (next_episode, _new_episode(obs0, ep_seed))
                next_episode += 1
                expected += mean_len

    fill()
    while prefix_steps < num_steps:
        live = [i for i, slot in enumerate(slots) if slot is not None]
        obs = np.stack([slots[i][1]["observations"][-1] for i in live])
        actions = behavior(obs, space, [slots[i][1]["rng"] for i in live])
        for a, i in zip(actions, live):
            k, ep = slots[i]
            if _step(envs[i], ep, a):
                finished[k] = _close(ep)
                finished_steps += len(ep["actions"])
                slots[i] = None
        bar.update(len(live))
        while prefix in finished and prefix_steps < num_steps:
            prefix_steps += len(finished[prefix]["actions"])
            prefix += 1
        if prefix_steps < num_steps:
            fill()
    bar.close()
    for e in envs:
        e.close()
    return [finished[k] for k in range(first_episode, prefix)]


def collect_history(env: str, segments: list[tuple[object, int]], seed: int = 0, progress: bool = True,
                    desc: str | None = None) -> list[dict]:
    """A learner's history in whole episodes: one simulator, episodes one after the other, as the
    learner collected them.

    Episode ``k`` starts at frame ``F_k`` (the transitions of the episodes before it) and is played to its
    end by the behaviour of the segment that frame falls in; episodes start while ``F_k`` is below the
    segments' total, so the last one runs over it by less than one episode.

    Args:
        env: short env name.
        segments: ``(behavior, frames)`` in the learner's order.
        seed: base seed (episode ``k``'s seed is ``seed * 1_000_003 + k``, as in :func:`collect_episodes`).
        progress: show a tqdm bar.
        desc: the bar's label.
    """
    bounds = np.cumsum([frames for _, frames in segments])
    if not len(bounds) or bounds[-1] <= 0:
        raise ValueError("collect_history needs segments with frames")
    e = gym_make(env)
    space = e.action_space
    episodes, frame = [], 0
    bar = tqdm(total=int(bounds[-1]), disable=not show_bars(progress), desc=desc or f"{env} history", unit="step",
               smoothing=0.05)
    while frame < bounds[-1]:
        behavior = segments[int(np.searchsorted(bounds, frame, side="right"))][0]
        ep_seed = seed * EPISODE_SEED_STRIDE + len(episodes)
        obs0, _ = e.reset(seed=ep_seed)
        ep = _new_episode(obs0, ep_seed)
        while not _step(e, ep, behavior(ep["observations"][-1][None], space, [ep["rng"]])[0]):
            pass
        episodes.append(_close(ep))
        frame += len(ep["actions"])
        bar.update(len(ep["actions"]))
    bar.close()
    e.close()
    return episodes


def _shard_worker(args, in_pool: bool = True):
    if in_pool:  # one thread per worker process; never change the caller's own setting
        torch.set_num_threads(1)
    env, behavior, steps, seed, num_envs, progress, desc, position = args
    return collect_episodes(env, behavior, steps, seed, num_envs, progress=progress,
                            desc=f"{desc} [{position + 1}]", position=position)


def collect_sharded(env: str, behavior, num_steps: int, seed: int = 0, num_envs: int = 32, shards: int = 2,
                    workers: int | None = None, progress: bool = True, desc: str | None = None) -> list[dict]:
    """:func:`collect_episodes` split into ``shards`` independent parts, run in ``workers`` processes.

    Shard ``i`` collects whole episodes holding at least ``num_steps / shards`` transitions with seed
    ``seed * 64 + i`` (so the total runs over ``num_steps`` by less than one episode per shard); the result
    depends on ``shards`` but not on ``workers`` (1 runs them one after the other in this process).
    """
    if not 1 <= shards <= 64:
        raise ValueError(f"shards must be in 1..64, got {shards}")
    shards = min(shards, num_steps)
    sizes = [num_steps // shards + (i < num_steps % shards) for i in range(shards)]
    desc = desc or f"{env} {behavior.name}"
    jobs = [(env, behavior, n, seed * 64 + i, num_envs, progress, desc, i) for i, n in enumerate(sizes)]
    workers = min(shards, workers if workers is not None else (os.cpu_count() or 1))
    if num_steps < 20_000:  # not worth a process start
        workers = 1
    if workers <= 1:
        parts = [_shard_worker(job, in_pool=False) for job in jobs]
    else:
        ctx = multiprocessing.get_context("spawn")
        # one thread per worker for numpy's BLAS too (the behaviour's float64 GEMMs), set before they start
        with child_threads(1), ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            parts = list(pool.map(_shard_worker, jobs))
    return [ep for part in parts for ep in part]
