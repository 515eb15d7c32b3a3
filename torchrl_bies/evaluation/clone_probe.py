"""Why a behaviour clone scores where it does: its actions next to the dataset's, near the states it visits.

A clone is an MSE fit to every row of its dataset at once, so where the rows of one part of a composite
dataset (``medium-expert``, ``mixed``) fill a region of state space, the clone's action there follows that
part, whatever the other parts do in the same region. The probe takes states a clone visited in the real
environment and, for each, the ``k`` dataset rows nearest to it in the policy's normalised coordinates: how
many come from each part, and what their actions average to, next to the clone's own action there.

Example:
    >>> import torch
    >>> z = torch.tensor([[0.0], [0.1], [0.2], [5.0]])
    >>> actions = torch.tensor([[1.0], [0.0], [0.0], [-1.0]])
    >>> labels = part_labels([1, 3])  # rows 0 | 1-3: two parts, in the composite's order
    >>> rows = neighbour_actions(z, actions, labels, torch.tensor([[0.05]]), k=2, parts=("medium", "expert"))
    >>> rows[0]["parts"]["medium"], rows[0]["parts"]["expert"]
    ({'rows': 1, 'mean_action': [1.0]}, {'rows': 1, 'mean_action': [0.0]})
    >>> rows[0]["mean_action"], rows[0]["radius"]
    ([0.5], 0.05)
"""
from __future__ import annotations

import torch

__all__ = ["nearest_rows", "part_labels", "neighbour_actions", "mean_abs"]


def part_labels(lengths) -> torch.Tensor:
    """Row labels ``0 .. len(lengths) - 1`` of a dataset made by concatenating parts of these lengths."""
    lengths = torch.as_tensor(list(lengths), dtype=torch.long)
    if (lengths < 0).any():
        raise ValueError(f"part lengths must be >= 0, got {lengths.tolist()}")
    return torch.repeat_interleave(torch.arange(len(lengths)), lengths)


def nearest_rows(z: torch.Tensor, queries: torch.Tensor, k: int, chunk: int = 262_144
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """Squared distances and indices (``[Q, k]``, nearest first) of each query's ``k`` nearest rows of ``z``.

    Exact (differences squared, not the matrix-product shortcut ``cdist`` takes for speed); ``z`` is
    scanned in chunks of ``chunk`` rows, each chunk's top-k merged into a running one, so memory stays
    ``O(Q * chunk)`` whatever the dataset's size. Non-finite distances rank last. Runs on ``z``'s device.
    """
    if z.ndim != 2 or queries.ndim != 2 or z.shape[1] != queries.shape[1]:
        raise ValueError(f"z [N, d] and queries [Q, d] must share d, got {tuple(z.shape)} and {tuple(queries.shape)}")
    if not 1 <= k <= z.shape[0]:
        raise ValueError(f"k must be in [1, {z.shape[0]}] (the number of rows), got {k}")
    queries = queries.to(device=z.device, dtype=z.dtype)
    best_d = torch.empty((queries.shape[0], 0), dtype=z.dtype, device=z.device)
    best_i = torch.empty((queries.shape[0], 0), dtype=torch.long, device=z.device)
    for start in range(0, z.shape[0], chunk):  # chunks, not rows: a few for millions of rows
        block = z[start:start + chunk]
        d2 = torch.cdist(queries, block, compute_mode="donot_use_mm_for_euclid_dist").square()
        d2, pos = d2.nan_to_num(nan=float("inf")).topk(min(k, block.shape[0]), dim=1, largest=False)
        d, i = torch.cat([best_d, d2], dim=1), torch.cat([best_i, pos + start], dim=1)
        best_d, keep = d.topk(min(k, d.shape[1]), dim=1, largest=False)
        best_i = i.gather(1, keep)
    return best_d, best_i


def _rounded(t: torch.Tensor, digits: int = 4) -> list[float]:
    return [round(float(v), digits) for v in t]


def mean_abs(action: list[float]) -> float:
    """Mean absolute component of an action: how hard it acts, whatever its direction."""
    return sum(abs(v) for v in action) / len(action)


def neighbour_actions(z: torch.Tensor, actions: torch.Tensor, labels: torch.Tensor, queries: torch.Tensor,
                      k: int, parts: tuple[str, ...], chunk: int = 262_144) -> list[dict]:
    """For each query state: the ``k`` nearest rows' mean action, and per part their count and mean action.

    Args:
        z: the dataset's states ``[N, d]``, in the coordinates the distance is measured in (the policy's
            normalised ones).
        actions: the rows' actions ``[N, a]``.
        labels: each row's part, ``0 .. len(parts) - 1`` (:func:`part_labels`).
        queries: the probed states ``[Q, d]``, in ``z``'s coordinates.
        k: rows per query.
        parts: the parts' names, in label order.

    Returns one dict per query: ``radius`` (distance to the k-th row), ``mean_action`` (over the ``k``
    rows) and ``parts`` (name -> ``rows``, ``mean_action``; ``mean_action`` is ``None`` for a part with no
    row among them).
    """
    if labels.shape[0] != z.shape[0] or actions.shape[0] != z.shape[0]:
        raise ValueError(f"z, actions and labels must have one row each per transition, got {z.shape[0]}, "
                         f"{actions.shape[0]} and {labels.shape[0]}")
    if labels.numel() and not 0 <= int(labels.min()) <= int(labels.max()) < len(parts):
        raise ValueError(f"labels must be in [0, {len(parts) - 1}] (one per part of {parts})")
    d2, idx = nearest_rows(z, queries, k, chunk)
    near_a, near_l = actions[idx], labels[idx]  # [Q, k, a], [Q, k]
    one_hot = torch.nn.functional.one_hot(near_l, len(parts)).to(actions.dtype)  # [Q, k, P]
    counts = one_hot.sum(1)  # [Q, P]
    part_means = torch.einsum("qkp,qka->qpa", one_hot, near_a) / counts.clamp_min(1).unsqueeze(-1)
    out = []
    for q in range(queries.shape[0]):  # the probed states: a handful, not rows
        out.append({
            "radius": round(float(d2[q, -1].sqrt()), 4),
            "mean_action": _rounded(near_a[q].mean(0)),
            "parts": {name: {"rows": int(counts[q, p]),
                             "mean_action": _rounded(part_means[q, p]) if counts[q, p] else None}
                      for p, name in enumerate(parts)},
        })
    return out
