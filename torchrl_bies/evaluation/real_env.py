"""Evaluating a deterministic policy in the real Gymnasium MuJoCo v5 task.

``n`` episodes run side by side (one simulator each, one batched policy call
per step); episode ``i`` is reset with seed ``seed + i``, so an evaluation is
reproducible and independent of any training RNG. The policy runs at one torch thread whatever the
run's thread count: its matmuls on a few rows gain nothing from more, and a multi-threaded kernel may
round differently (seen on an AMD EPYC: another return at ``threads=2``), which the simulator then
amplifies, so a run's scores are the same at any thread count.

Example:
    >>> import torch
    >>> from torchrl_bies.policies.mlp import MLPPolicy
    >>> out = evaluate_policy("hopper", MLPPolicy(11, 3, hidden=(8,)), episodes=2, seed=0)
    >>> sorted(out)
    ['length', 'returns', 'score_mean', 'score_std', 'scores']
    >>> out = evaluate_policy("hopper", MLPPolicy(11, 3, hidden=(8,)), episodes=1, record=True)
    >>> out["observations"][0].shape == (out["length"][0], 11), out["actions"][0].shape[1]
    (True, 3)
"""
from __future__ import annotations

import numpy as np
import torch
from tqdm.auto import tqdm

from torchrl_bies.runtime import intra_op_threads, module_device, show_bars
from torchrl_bies.tasks import gym_make, normalized_score

__all__ = ["evaluate_policy"]


@torch.no_grad()
def evaluate_policy(env: str, policy: torch.nn.Module, episodes: int = 10, seed: int = 0,
                    max_steps: int = 1000, ref_scores: tuple[float, float] | None = None,
                    progress: bool = False, record: bool = False) -> dict:
    """Undiscounted returns and normalised scores of ``policy`` (obs -> action) over ``episodes`` episodes.

    ``record`` adds each episode's ``observations`` and ``actions`` (arrays ``[length, dim]``, the state an
    action was taken in and that action) to the result, for probes of where a policy goes.

    ``progress`` shows a transient bar (real-env steps of all episodes, with the episodes still running)
    on a terminal; it leaves no line behind, so it nests under the ES bar.
    """
    envs = [gym_make(env, max_episode_steps=max_steps) for _ in range(episodes)]
    obs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]).astype(np.float32)
    returns = np.zeros(episodes)
    length = np.zeros(episodes, dtype=np.int64)
    running = np.ones(episodes, dtype=bool)
    visited = [[] for _ in range(episodes)] if record else None
    taken = [[] for _ in range(episodes)] if record else None
    device = module_device(policy)
    bar = tqdm(total=episodes * max_steps, desc=f"real-env eval ({episodes} episodes)", unit="step", leave=False,
               disable=not show_bars(progress), smoothing=0.1)
    while running.any():
        live = np.flatnonzero(running)
        with intra_op_threads(1):  # the same actions at any thread count (see the module's docstring)
            actions = policy(torch.as_tensor(obs[live], device=device)).cpu().numpy()
        for k, i in enumerate(live):
            if record:
                visited[i].append(obs[i].copy())
                taken[i].append(actions[k])
            o, r, term, trunc, _ = envs[i].step(actions[k])
            returns[i] += r
            length[i] += 1
            obs[i] = o
            if term or trunc:
                running[i] = False
                bar.total -= max_steps - int(length[i])  # an episode that ended early shortens the total
        bar.update(live.size)
        bar.set_postfix(running=int(running.sum()), refresh=False)
    bar.close()
    for e in envs:
        e.close()
    scores = normalized_score(env, returns, ref_scores)
    out = {"returns": returns.tolist(), "scores": scores.tolist(), "length": length.tolist(),
           "score_mean": float(scores.mean()), "score_std": float(scores.std())}
    if record:
        out["observations"] = [np.stack(v) for v in visited]
        out["actions"] = [np.stack(v) for v in taken]
    return out
