"""Model-only deployment rules: which θ of an ES run to deploy, chosen without the real environment.

An ES run's final θ is what the search ends with; on a narrow dataset its model return may keep
rising while its real score falls (model exploitation). A deployment rule picks, from the θ that
were evaluated during the run, the one a model-only signal trusts. The real score of the chosen θ
is the one already measured at its iteration, so a rule only *reads* real scores to report them,
never to choose.

- :func:`uncertainty_stop`: early stopping on θ's own model disagreement (``model_J_q``): deploy the
  last evaluated θ before that disagreement exceeds ``factor`` × its value at iteration 1.

Example:
    >>> rows = [{"iteration": 1, "model_J_q": -0.010, "eval_score": None},
    ...         {"iteration": 10, "model_J_q": -0.015, "eval_score": 60.0},
    ...         {"iteration": 20, "model_J_q": -0.030, "eval_score": 30.0}]
    >>> uncertainty_stop(rows, initial_score=40.0)
    {'rule': 'uncertainty_stop', 'iteration': 10, 'score': 60.0, 'crossed_at': 20}
    >>> uncertainty_stop(rows, initial_score=40.0, factor=1.2)["iteration"]  # iteration 10 crosses: θ₀
    0
"""
from __future__ import annotations

import math

__all__ = ["SAFEGUARD_FACTOR", "uncertainty_stop"]

#: the disagreement growth that stops: fixed a priori ("it doubles"), never tuned (docs/results_preamble.md)
SAFEGUARD_FACTOR = 2.0


def _num(value) -> float | None:
    """A metrics value (a float, or a CSV string, empty for missing) as a float, or ``None``."""
    if value is None or value == "":
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def uncertainty_stop(history: list[dict], initial_score: float | None, factor: float = SAFEGUARD_FACTOR
                     ) -> dict | None:
    """The θ to deploy by θ's own model disagreement, from a run's metrics rows (``iteration``,
    ``model_J_q``, ``eval_score``; floats or CSV strings).

    ``q₁`` is ``model_J_q`` at the first row. Walking the rows with a real evaluation in order, the first
    whose ``model_J_q < factor · q₁`` (q ≤ 0: more disagreement) stops the walk, and the previous
    evaluated θ is deployed (iteration 0, θ₀, scored ``initial_score``, if there is none). A non-finite
    ``model_J_q`` (a diverged rollout) counts as crossing. If no evaluated row crosses, the last
    evaluated θ is deployed.

    Returns ``{"rule", "iteration", "score", "crossed_at"}`` (``crossed_at`` ``None`` when nothing crossed),
    or ``None`` for a run without iterations or without a finite ``model_J_q`` at its first row.
    """
    if factor <= 1:
        raise ValueError(f"factor must be > 1 (a growth of the disagreement), got {factor}")
    if not history:
        return None
    q1 = _num(history[0].get("model_J_q"))
    if q1 is None:
        return None
    deployed, score, crossed = 0, initial_score, None
    for row in history:
        real = _num(row.get("eval_score"))
        if real is None:
            continue
        q = _num(row.get("model_J_q"))
        if q is None or q < factor * q1:
            crossed = int(float(row["iteration"]))
            break
        deployed, score = int(float(row["iteration"])), real
    return {"rule": "uncertainty_stop", "iteration": deployed, "score": score, "crossed_at": crossed}
