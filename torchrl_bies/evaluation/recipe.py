"""Round 3 of ``docs/smdp_budget.md``: a shorter S-MDP recipe judged by what the S-MDP is for.

A candidate recipe (a gradient-step budget below the reference's) is judged per env against the reference
on the same datasets and seeds, by the declared rule: with ``m`` the seeds' mean, ``s`` their sample std and
``tol = 2·√(s_ref²/n_ref + s_C²/n_C)``,

- (a) open-loop 100-step MSE: ``m_C ≤ m_ref + tol`` (lower is better), and no seed of C above
  :data:`DIVERGENCE_FACTOR` × the reference's largest (the amendment of 2026-12-24 18:13);
- (b) BiES's final score: ``m_C ≥ m_ref − tol``, and ``m_C`` not below the reference's lowest seed (the
  amendment of 2026-12-24 19:15: "within the seeds' spread of today's");
- (c) every BiES seed of C ends above its BC start (θ₀'s score, the same for both recipes).

A candidate passes if it passes on every env; an env with fewer than the declared seeds on either side is
``incomplete`` (no verdict).

Example:
    >>> ref = EnvRecord(open_loop=[0.09, 0.10, 0.11], final=[90.0, 92.0, 94.0], bc=[38.0, 55.0, 38.0])
    >>> short = EnvRecord(open_loop=[0.20, 0.22, 0.21], final=[91.0, 90.0, 93.0], bc=[38.0, 55.0, 38.0])
    >>> v = judge_env(ref, short)
    >>> v["open_loop_ok"], v["final_ok"], v["above_bc"], v["passes"]
    (False, True, True, False)
"""
from __future__ import annotations

import dataclasses
import math
import statistics

__all__ = ["CANDIDATES", "ROUNDS", "ENVS", "SEEDS", "EnvRecord", "tolerance", "judge_env", "judge"]

#: each round's declared candidates: name -> ``model.train.max_gradient_steps``, judged in this order (round 4's
#: B: the reference's budget with the bfloat16 training step, docs/smdp_budget.md)
ROUNDS = {3: {"S10": 38_870, "S20": 77_740}, 4: {"B": 155_480}}
#: round 3's candidates
CANDIDATES = ROUNDS[3]
#: test (a) fails where a candidate seed's open-loop MSE exceeds this times the reference's largest (the
#: amendment of 2026-12-24 18:13, docs/smdp_budget.md)
DIVERGENCE_FACTOR = 10.0
#: the declared tasks (``<env>-medium``) and seeds
ENVS = ("hopper", "walker2d", "halfcheetah")
SEEDS = (0, 1, 2)


@dataclasses.dataclass
class EnvRecord:
    """One recipe's numbers on one env, one entry per seed (in seed order; missing seeds left out)."""

    open_loop: list[float] = dataclasses.field(default_factory=list)  #: 100-step open-loop MSE per S-MDP
    final: list[float] = dataclasses.field(default_factory=list)  #: BiES's final real score per run
    bc: list[float] = dataclasses.field(default_factory=list)  #: each run's θ₀ (BC) score


def tolerance(ref: list[float], cand: list[float]) -> float:
    """``2·√(s_ref²/n_ref + s_C²/n_C)``, ``s`` the sample std over seeds.

    >>> round(tolerance([1.0, 2.0, 3.0], [1.0, 2.0, 3.0]), 4)
    1.633
    """
    return 2.0 * math.sqrt(statistics.variance(ref) / len(ref) + statistics.variance(cand) / len(cand))


def _mean_std(xs: list[float]) -> tuple[float, float]:
    return statistics.fmean(xs), statistics.stdev(xs)


def judge_env(ref: EnvRecord, cand: EnvRecord, seeds: int = len(SEEDS)) -> dict:
    """The rule's three tests on one env; ``passes`` is ``None`` while either side has other than ``seeds``
    seeds of a measure, except that a candidate seed ending at or below its BC start fails test (c), and so
    the env, at once (no later seed can undo it). A candidate's non-finite open-loop MSE or score fails; a
    non-finite reference value raises (the reference itself is broken, which is no verdict on the candidate).
    A candidate's non-finite open-loop MSE fails (a) and a non-finite score fails (b) and (c); the other tests
    are read as they are, so that every number is reported for what it is.

    >>> judge_env(EnvRecord(), EnvRecord(final=[24.3], bc=[28.3]))["passes"]
    False
    """
    out = {"ref": ref, "cand": cand, "open_loop_ok": None, "final_ok": None, "above_bc": None, "passes": None,
           "open_loop_tol": None, "final_tol": None}
    complete = all(len(x) == seeds for x in (ref.open_loop, cand.open_loop, ref.final, cand.final, cand.bc))
    if not complete:
        if any(f <= b for f, b in zip(cand.final, cand.bc)):
            return {**out, "above_bc": False, "passes": False}
        return out
    if not all(math.isfinite(v) for x in (ref.open_loop, ref.final) for v in x):
        raise ValueError(f"the reference has a non-finite open-loop MSE or score ({ref}): no verdict")
    if all(math.isfinite(v) for v in cand.open_loop):
        out["open_loop_tol"] = tolerance(ref.open_loop, cand.open_loop)
        # the amendment of 2026-12-24 18:13: a seed diverging open-loop (> 10x the reference's largest) fails (a)
        out["open_loop_ok"] = (statistics.fmean(cand.open_loop) <= statistics.fmean(ref.open_loop)
                               + out["open_loop_tol"] and max(cand.open_loop) <= DIVERGENCE_FACTOR * max(ref.open_loop))
    else:
        out["open_loop_ok"] = False
    if all(math.isfinite(v) for v in cand.final):
        out["final_tol"] = tolerance(ref.final, cand.final)
        # the amendment of 2026-12-24 19:15: the mean may not fall below the reference's lowest seed either
        m = statistics.fmean(cand.final)
        out["final_ok"] = m >= statistics.fmean(ref.final) - out["final_tol"] and m >= min(ref.final)
        out["above_bc"] = all(f > b for f, b in zip(cand.final, cand.bc))
    else:
        out["final_ok"] = out["above_bc"] = False
    out["passes"] = out["open_loop_ok"] and out["final_ok"] and out["above_bc"]
    return out


def judge(records: dict[str, dict[str, EnvRecord]], candidates: dict[str, int] | None = None) -> dict:
    """The round's verdict from ``records[recipe][env]`` (``"reference"`` and the round's ``candidates``,
    default :data:`CANDIDATES`).

    Returns ``{"envs": {name: {env: judge_env(...)}}, "passes": {name: True | False | None}, "adopted": name or
    None, "decided": bool}``: the candidates are judged in :data:`CANDIDATES` order and the first that passes
    is adopted; the round is decided once a candidate passes or every candidate has failed.

    >>> ref = EnvRecord([0.1, 0.1, 0.12], [90.0, 92.0, 94.0], [38.0, 55.0, 38.0])
    >>> good = EnvRecord([0.1, 0.11, 0.1], [91.0, 92.0, 93.0], [38.0, 55.0, 38.0])
    >>> out = judge({"reference": {e: ref for e in ENVS}, "S10": {e: good for e in ENVS}})
    >>> out["passes"], out["adopted"], out["decided"]
    ({'S10': True, 'S20': None}, 'S10', True)
    """
    candidates = CANDIDATES if candidates is None else candidates
    envs, passes = {}, {}
    for name in candidates:
        envs[name] = {env: judge_env(records.get("reference", {}).get(env, EnvRecord()),
                                     records.get(name, {}).get(env, EnvRecord())) for env in ENVS}
        verdicts = [v["passes"] for v in envs[name].values()]
        passes[name] = False if False in verdicts else (True if all(verdicts) else None)
    adopted, decided = None, False
    for name in candidates:  # in the declared order: the first to pass wins; an undecided one blocks the rest
        if passes[name] is None:
            break
        if passes[name]:
            adopted, decided = name, True
            break
    else:
        decided = True  # every candidate failed: the reference stays
    return {"envs": envs, "passes": passes, "adopted": adopted, "decided": decided}
