"""Vectorised, deterministic collection of behaviour episodes in Gymnasium MuJoCo v5.

``collect_episodes`` steps ``num_envs`` real environments side by side, asks the
behaviour for all their actions in one batched call, and returns complete
episodes in Minari's layout (``observations`` has one more row than the other
fields). It stops at exactly ``num_steps`` transitions; episodes still running
then are closed as truncated (their last next-observation is real).

Determinism: every episode is reset with its own seed ``seed * 1_000_003 + k``
(k counts episodes in start order), uniform actions come from a NumPy
generator seeded with ``seed`` and policy sampling from a forked torch RNG
seeded with ``seed``; the result does not depend on the global RNG state.

Example:
    >>> eps = collect_episodes("hopper", RandomBehavior(), num_steps=50, seed=0, num_envs=4)
    >>> sum(len(e["actions"]) for e in eps)
    50
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from tqdm.auto import tqdm

from torchrl_bies.tasks import gym_make
from torchrl_bies.runtime import show_bars

__all__ = ["RandomBehavior", "PolicyBehavior", "LinearBehavior", "collect_episodes", "collect_sharded",
           "EPISODE_SEED_STRIDE"]

EPISODE_SEED_STRIDE = 1_000_003


class RandomBehavior:
    """Uniform actions within the action bounds (D4RL's and Minari's ``random``)."""

    name = "random"

    def __call__(self, obs: np.ndarray, space: gym.spaces.Box, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(space.low, space.high, size=(obs.shape[0], *space.shape)).astype(np.float32)


@dataclasses.dataclass
class PolicyBehavior:
    """A TorchRL actor queried in batch; stochastic (``RANDOM``) by default, as in training."""

    actor: torch.nn.Module
    exploration: ExplorationType = ExplorationType.RANDOM
    name: str = "policy"

    @torch.no_grad()
    def __call__(self, obs: np.ndarray, space: gym.spaces.Box, rng: np.random.Generator) -> np.ndarray:
        td = TensorDict(observation=torch.as_tensor(obs, dtype=torch.float32), batch_size=[obs.shape[0]])
        with set_exploration_type(self.exploration):
            action = self.actor(td)["action"]
        return action.numpy().clip(space.low, space.high)


@dataclasses.dataclass
class LinearBehavior:
    """A noisy linear policy ``a = clip(W s + b + σ ξ)``, ξ ~ N(0, I) from the collection's generator:
    a behaviour of another kind than the SAC snapshots (no network, isotropic noise)."""

    weight: np.ndarray  # [act_dim, obs_dim]
    bias: np.ndarray  # [act_dim]
    noise_std: float = 0.1
    name: str = "linear"

    def __call__(self, obs: np.ndarray, space: gym.spaces.Box, rng: np.random.Generator) -> np.ndarray:
        mean = obs @ self.weight.T + self.bias
        noise = self.noise_std * rng.standard_normal(mean.shape)
        return (mean + noise).clip(space.low, space.high).astype(np.float32)


def _new_episode(obs: np.ndarray, seed: int) -> dict:
    return {"seed": seed, "observations": [obs], "actions": [], "rewards": [],
            "terminations": [], "truncations": []}


def _close(ep: dict) -> dict:
    return {
        "seed": ep["seed"],
        "observations": np.asarray(ep["observations"], dtype=np.float32),
        "actions": np.asarray(ep["actions"], dtype=np.float32),
        "rewards": np.asarray(ep["rewards"], dtype=np.float32),
        "terminations": np.asarray(ep["terminations"], dtype=bool),
        "truncations": np.asarray(ep["truncations"], dtype=bool),
    }


def collect_episodes(env: str, behavior, num_steps: int, seed: int = 0, num_envs: int = 32,
                     first_episode: int = 0, progress: bool = True, desc: str | None = None,
                     position: int | None = None) -> list[dict]:
    """Collects exactly ``num_steps`` transitions of ``behavior`` in ``env``.

    Args:
        env: short env name (``hopper``, ``halfcheetah``, ``walker2d``).
        behavior: ``RandomBehavior()`` or ``PolicyBehavior(actor)``.
        num_steps: transitions to collect.
        seed: base seed (episode resets, uniform actions, policy sampling).
        num_envs: environments stepped side by side.
        first_episode: index of the first episode (for seeds continuing across calls).
        progress: show a tqdm bar.
        desc: the bar's label.
        position: the bar's line (for bars of parallel workers).

    Returns:
        Episodes in start order, each a dict of NumPy arrays in Minari's layout
        plus its reset ``seed``.
    """
    if num_steps <= 0:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    num_envs = min(num_envs, num_steps)
    envs = [gym_make(env) for _ in range(num_envs)]
    space = envs[0].action_space
    rng = np.random.default_rng(seed)
    next_episode = first_episode
    running, done_eps = [], []
    for e in envs:
        ep_seed = seed * EPISODE_SEED_STRIDE + next_episode
        obs, _ = e.reset(seed=ep_seed)
        e.action_space.seed(ep_seed)
        running.append((next_episode, _new_episode(obs, ep_seed)))
        next_episode += 1
    steps = 0
    bar = tqdm(total=num_steps, disable=not show_bars(progress), desc=desc or f"{env} {behavior.name}",
               unit="step", smoothing=0.05, position=position)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        while steps < num_steps:
            active = min(num_envs, num_steps - steps)
            obs = np.stack([running[i][1]["observations"][-1] for i in range(active)])
            actions = behavior(obs, space, rng)
            for i in range(active):
                e = envs[i]
                o, r, term, trunc, _ = e.step(actions[i])
                ep = running[i][1]
                ep["actions"].append(actions[i])
                ep["rewards"].append(r)
                ep["terminations"].append(term)
                ep["truncations"].append(trunc)
                ep["observations"].append(o)
                if term or trunc:
                    done_eps.append((running[i][0], _close(ep)))
                    ep_seed = seed * EPISODE_SEED_STRIDE + next_episode
                    obs0, _ = e.reset(seed=ep_seed)
                    running[i] = (next_episode, _new_episode(obs0, ep_seed))
                    next_episode += 1
            steps += active
            bar.update(active)
    bar.close()
    for k, ep in running:
        if ep["actions"]:
            ep["truncations"][-1] = True
            done_eps.append((k, _close(ep)))
    for e in envs:
        e.close()
    done_eps.sort(key=lambda x: x[0])
    return [ep for _, ep in done_eps]


def _shard_worker(args, in_pool: bool = True):
    if in_pool:  # one thread per worker process; never change the caller's own setting
        torch.set_num_threads(1)
    env, behavior, steps, seed, num_envs, progress, desc, position = args
    return collect_episodes(env, behavior, steps, seed, num_envs, progress=progress,
                            desc=f"{desc} [{position + 1}]", position=position)


def collect_sharded(env: str, behavior, num_steps: int, seed: int = 0, num_envs: int = 32, shards: int = 2,
                    workers: int | None = None, progress: bool = True, desc: str | None = None) -> list[dict]:
    """:func:`collect_episodes` split into ``shards`` independent parts, run in ``workers`` processes.

    Shard ``i`` collects ``num_steps / shards`` steps with seed ``seed * 64 + i``; the result depends on
    ``shards`` but not on ``workers`` (1 runs them one after the other in this process).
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
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            parts = list(pool.map(_shard_worker, jobs))
    return [ep for part in parts for ep in part]
