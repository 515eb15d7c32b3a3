"""Why a method wins or loses on a task: the per-task diagnostics behind the results text (issue #9, item 5).

The claims text explains each verdict with the same few facts about the search; this module computes them
from the archived runs, so the text can cite a generated table instead of numbers typed by hand:

- **gain**: final score − the run's start (BC for the methods that start from it), mean over seeds;
- **drop**: best − final score, the late loss a budget that ends mid-collapse shows (0: it ends at its best);
- **cos**: the median over iterations of cos(g^r, g^q), the two objectives' ES gradients (BiES only): near
  −1 they point against each other and MGDA's common direction is short, near 0 it is not shortened;
- **α**: the median MGDA weight on g^r (BiES only);
- **step**: the median over iterations of ||θ_{t+1} − θ_t||, what the optimiser made of the search direction
  (SGD: lr·||g||, short where MGDA's common direction is; Adam: at most about lr·√d, exactly that on the
  first step, whatever g's scale, and less where g's signs flip between iterations), so
  methods with different optimisers can be compared by how far they move (runs from before it was logged
  have none);
- **M − E**: model score − real score of the final θ (its last evaluation): > 0, the S-MDP promises more
  than the policy delivers (exploitation); < 0, it under-predicts;
- **length**: the final θ's mean real episode length (``summary.json``'s ``final_length``; runs from
  before it was logged have none): with the score it tells a policy that falls, stands or moves (on
  hopper and walker2d; halfcheetah's episodes never end early).

Example:
    >>> rows = [{"iteration": "1", "alpha": "0.4", "grad_cos": "-0.5", "step_norm": "0.2", "model_score": "",
    ...          "eval_score": ""},
    ...         {"iteration": "2", "alpha": "0.5", "grad_cos": "-0.3", "step_norm": "0.1", "model_score": "50",
    ...          "eval_score": "45"}]
    >>> run = {"env": "hopper", "level": "medium", "algo": "bies", "seed": 0, "final_score": 45.0,
    ...        "best_score": 47.0, "initial_score": 40.0, "metrics": rows}
    >>> d = run_diagnosis(run)
    >>> d["gain"], d["drop"], round(d["cos"], 2), round(d["alpha"], 2), round(d["step"], 2), d["model_gap"]
    (5.0, 2.0, -0.4, 0.45, 0.15, 5.0)
"""
from __future__ import annotations

import math
import statistics

from torchrl_bies.evaluation.paper import PAPER_TABLES, seed_runs
from torchrl_bies.evaluation.results import without_alpha

__all__ = ["run_diagnosis", "diagnosis_table", "DIAGNOSED_METHODS"]

#: the methods of the claims whose searches the table diagnoses (BC has no search)
DIAGNOSED_METHODS = ("bies", "es_wp", "bies_no_bc")


def _number(value) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _median(rows: list[dict], key: str) -> float | None:
    values = [v for v in (_number(r.get(key)) for r in rows) if v is not None]
    return statistics.median(values) if values else None


def run_diagnosis(run: dict) -> dict:
    """One run's ``gain``, ``drop``, ``cos``, ``alpha``, ``step``, ``model_gap`` and ``length`` (see the module
    docstring); a fact the run does not log (no start score, no cosine, no step) is ``None``, and so is α for
    the methods without an MGDA weight (ES w/p logs a constant 1)."""
    final, best, start = (_number(run.get(k)) for k in ("final_score", "best_score", "initial_score"))
    rows = run.get("metrics") or []
    evaluated = [r for r in rows if _number(r.get("eval_score")) is not None and _number(r.get("model_score"))
                 is not None]
    last = evaluated[-1] if evaluated else None
    return {
        "gain": None if final is None or start is None else final - start,
        "drop": None if final is None or best is None else best - final,
        "cos": _median(rows, "grad_cos"),
        "alpha": None if without_alpha(run.get("algo") or "") else _median(rows, "alpha"),
        "step": _median(rows, "step_norm"),
        "model_gap": None if last is None else _number(last["model_score"]) - _number(last["eval_score"]),
        "length": _number(run.get("final_length")),
    }


#: how each fact is printed: scores to 0.1 (signed where the sign is the point), cosine and α to 0.01, step to 0.001
_FORMATS = {"gain": "{:+.1f}", "drop": "{:.1f}", "cos": "{:+.2f}", "alpha": "{:.2f}", "step": "{:.3f}",
            "model_gap": "{:+.1f}", "length": "{:.0f}"}
#: the facts one seed can dominate (a single late collapse): their cells also show the range over seeds
_RANGED = ("drop", "model_gap", "length")


def _format(value: float, key: str) -> str:
    text = _FORMATS[key].format(value)
    return text[1:] if text[0] in "+-" and float(text) == 0 else text  # 0.0, not "-0.0" or "+0.0"


def _cell(values: list, key: str) -> str:
    """The mean over the seeds that have the fact; ``[lo, hi]`` over them for :data:`_RANGED` facts; ``(k/n)``
    when only k of the n seeds have it."""
    have = [v for v in values if v is not None]
    if not have:
        return "–"
    text = _format(sum(have) / len(have), key)
    if key in _RANGED and len(have) > 1:
        text += f" [{_format(min(have), key)}, {_format(max(have), key)}]"
    return text + (f" ({len(have)}/{len(values)})" if len(have) < len(values) else "")


def diagnosis_table(runs: list[dict], tasks=None, methods=DIAGNOSED_METHODS) -> str:
    """Markdown: per task with runs (default: Table 4's 15, in its order), per method, the mean over seeds of
    :func:`run_diagnosis`'s facts (with their range over seeds where one seed can dominate the mean), next to
    the final score and the seeds.

    >>> rows = [{"alpha": "0.5", "grad_cos": "-0.8", "model_score": "3", "eval_score": "2"}]
    >>> runs = [{"env": "halfcheetah", "level": "medium-replay", "algo": "bies", "seed": s, "final_score": 1.6,
    ...          "best_score": 2.0, "initial_score": 2.2, "metrics": rows} for s in (0, 1)]
    >>> print(diagnosis_table(runs).splitlines()[2])
    | halfcheetah-medium-replay | bies | 2 | 1.6 | -0.6 | 0.4 [0.4, 0.4] | -0.80 | 0.50 | – | +1.0 [+1.0, +1.0] | – |
    """
    if tasks is None:
        tasks = PAPER_TABLES["Table 4: BC initialisation, with vs without"][0]
    md = ["| task | method | seeds | final | gain over start | best − final | median cos(g^r, g^q) | median α | "
          "median ‖θ_{t+1} − θ_t‖ | M − E at the end | real episode length at the end |",
          "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for env, level in tasks:
        for method in methods:
            by_seed = seed_runs(runs, env, level, method)
            if not by_seed:
                continue
            facts = [run_diagnosis(r) for r in by_seed.values()]
            finals = [v for v in (_number(r.get("final_score")) for r in by_seed.values()) if v is not None]
            final = f"{sum(finals) / len(finals):.1f}" if finals else "–"
            md.append(f"| {env}-{level} | {method} | {len(by_seed)} | {final} | "
                      + " | ".join(_cell([f[k] for f in facts], k) for k in _FORMATS) + " |")
    return "\n".join(md)
