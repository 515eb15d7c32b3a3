"""The trade-off study's reading of its runs: weight trends, exploitation and the declared selection rule.

The protocol and the rule are in ``docs/results_preamble.md`` ("Study: a trade-off that carries
information"), written before the runs. This module applies them to archived runs
(:func:`torchrl_bies.evaluation.results.collect_runs`), so the choice is computed, never typed.

- :func:`weight_trend`: the medians of α (and of the constrained rule's multiplier λ) over the
  first and the last ``window`` iterations, and whether they trend (|Δα| ≥ 0.1 or λ changes by a
  factor ≥ 2);
- :func:`exploitation`: a run's final model score minus its final real score (M − E);
- :func:`select`: eligibility, wins against the same-family ES w/p, and the ranking of rule 2;
- :func:`held_out`: rule 3, the winner of the top two by their mean final score over seeds 1–2, once every
  (task, seed) has both, their ES w/p and BC;
- :func:`held_out_data`: what would make those runs unreadable (another edition's data, or a task and seed
  whose runs do not share one dataset);
- :func:`acceptance`: issue #50's acceptance for a winner over seeds 0–2 (means per task against its
  ES w/p and BC, the hopper-medium guard, weight trends, exploitation);
- :func:`linear_check`: its last item, the winner against BC on the noisy-linear dataset, seeds 0–2.

Example:
    >>> rows = [{"iteration": i, "alpha": 0.5 if i <= 50 else 0.8, "multiplier": ""} for i in range(1, 101)]
    >>> t = weight_trend(rows)
    >>> round(t["alpha_first"], 2), round(t["alpha_last"], 2), t["trends"]
    (0.5, 0.8, True)
"""
from __future__ import annotations

import math
import statistics

__all__ = ["weight_trend", "exploitation", "same_family_baseline", "select", "held_out", "held_out_data", "acceptance",
           "linear_check", "final_score", "select_round2", "round2_decision", "ROUND2_VARIANTS", "ROUND2_GAIN",
           "ALPHA_TREND", "MULTIPLIER_TREND",
           "BC_MARGIN", "EXPLOITATION_LIMIT", "WIN_MARGIN", "SGD_BASELINE", "ADAM_BASELINE"]

#: a weight trends when the median α of the last window differs from the first by this much ...
ALPHA_TREND = 0.1
#: ... or the median multiplier changes by this factor
MULTIPLIER_TREND = 2.0
#: eligibility: the final score may be below BC's by at most this much on a task
BC_MARGIN = 2.0
#: eligibility: no run may end with final model score − final real score above this
EXPLOITATION_LIMIT = 40.0
#: a win over ES w/p is a final score above it by more than this
WIN_MARGIN = 1.0
SGD_BASELINE, ADAM_BASELINE = "es_wp_sgd_decay", "es_wp_adam_crn"
#: rule 3 and the acceptance: the held-out seeds, and every seed the acceptance averages over
HELD_OUT_SEEDS, ALL_SEEDS = (1, 2), (0, 1, 2)
#: the screening's guard task (the acceptance: the winner may lose it to ES w/p by at most GUARD_MARGIN)
GUARD, GUARD_MARGIN = "hopper-medium", 2.0
#: of the other screening tasks (where ES w/p led the first edition's default), the winner's mean must beat ES w/p's
#: on at least this many
MIN_WINS = 5


def _num(value) -> float | None:
    if value is None or value == "":
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def weight_trend(rows: list[dict], window: int = 20) -> dict:
    """Medians of ``alpha`` and ``multiplier`` over the first and last ``window`` metrics rows.

    ``trends``: ``|α_last − α_first| ≥ ALPHA_TREND`` or the multiplier's ratio (larger over smaller,
    a zero median counted as 10⁻³) ≥ ``MULTIPLIER_TREND``; ``None`` without an α column. ``by``: which of
    the two made it trend (``"alpha"``, ``"multiplier"``, ``"both"``; ``None`` when it does not): a multiplier
    near zero trends by its ratio while α = 1/(1 + λ) barely moves.

    >>> rows = [{"alpha": "0.5", "multiplier": str(1.0 if i < 20 else 0.2)} for i in range(40)]
    >>> t = weight_trend(rows); t["multiplier_factor"], t["trends"], t["by"]
    (5.0, True, 'multiplier')
    """
    def medians(key):
        vals = [_num(r.get(key)) for r in rows]
        vals = [v for v in vals if v is not None]
        if len(vals) < 2:
            return None, None
        w = min(window, len(vals) // 2)
        return statistics.median(vals[:w]), statistics.median(vals[-w:])

    a0, a1 = medians("alpha")
    m0, m1 = medians("multiplier")
    factor = None
    if m0 is not None:
        lo, hi = sorted((max(m0, 1e-3), max(m1, 1e-3)))
        factor = hi / lo
    trends = by = None
    if a0 is not None:
        by_alpha = abs(a1 - a0) >= ALPHA_TREND
        by_multiplier = factor is not None and factor >= MULTIPLIER_TREND
        trends = by_alpha or by_multiplier
        by = {(True, True): "both", (True, False): "alpha", (False, True): "multiplier"}.get((by_alpha, by_multiplier))
    return {"alpha_first": a0, "alpha_last": a1, "multiplier_first": m0, "multiplier_last": m1,
            "multiplier_factor": factor, "trends": trends, "by": by}


def final_score(run: dict) -> float:
    """A run's final score; a null one (strict JSON's non-finite) is the worst, never a missing run.

    >>> final_score({"final_score": 40.0}), final_score({"final_score": None})
    (40.0, -inf)
    """
    return -math.inf if run.get("final_score") is None else float(run["final_score"])


def exploitation(run: dict) -> float | None:
    """Final model score minus final real score (normalised points); ``None`` if either is missing.

    >>> exploitation({"model_score": 90.0, "final_score": 40.0})
    50.0
    """
    m, e = _num(run.get("model_score")), _num(run.get("final_score"))
    return None if m is None or e is None else m - e


def same_family_baseline(config: dict | None, algo: str) -> str:
    """The ES w/p a variant faces: ``es_wp_sgd_decay`` for SGD variants, ``es_wp_adam_crn`` otherwise; read from
    the run's config when it has one, else from the name.

    >>> same_family_baseline(None, "bies_con_sgd_nocrn"), same_family_baseline({"optimizer": "adam"}, "x")
    ('es_wp_sgd_decay', 'es_wp_adam_crn')
    """
    optimizer = (config or {}).get("optimizer") or ("sgd" if "_sgd" in algo else "adam")
    return SGD_BASELINE if optimizer == "sgd" else ADAM_BASELINE


def select(finals: dict[str, dict[str, float]], bc: dict[str, float], exploit: dict[str, dict[str, float]],
           trend: dict[str, dict[str, bool | None]], tasks: list[str], variants: list[str],
           left_out: tuple[str, ...] = ()) -> dict:
    """Rule 1 and 2 of the declared selection on seed 0.

    Args:
        finals: ``{config: {task: final score}}``, baselines included.
        bc: ``{task: BC score}``.
        exploit: ``{config: {task: M − E}}``.
        trend: ``{config: {task: trends}}``.
        tasks: the screening tasks; a variant missing one of them, or whose task lacks BC's or its ES w/p's run,
            is not ranked (partial).
        variants: the BiES variants to rank.
        left_out: variants a declared amendment of the run order does not run (not ranked, not awaited).

    Returns ``{"complete", "rows", "ranking"}``: per variant its eligibility (and why not), wins, mean final
    score and trend count; ``ranking`` is the eligible variants best first (empty for a partial screening).
    The screening is complete when every variant still in the running has every task: one that rule 1
    already excludes (``why_not``) or that the run order leaves out is not waited for.

    >>> f = {"v_sgd": {"t": 50.0}, "es_wp_sgd_decay": {"t": 40.0}}
    >>> select(f, {"t": 30.0}, {"v_sgd": {"t": 5.0}}, {"v_sgd": {"t": True}}, ["t"], ["v_sgd"])["ranking"]
    ['v_sgd']
    """
    rows, complete = [], True
    for v in variants:
        have = finals.get(v, {})
        base = same_family_baseline(None, v)
        missing = [t for t in tasks if t not in have or t not in bc or t not in finals.get(base, {})]
        wins = sum(1 for t in tasks if t in have and t in finals.get(base, {}) and
                   have[t] > finals[base][t] + WIN_MARGIN)
        why = []
        for t in tasks:
            if t in have and t in bc and have[t] < bc[t] - BC_MARGIN:
                why.append(f"{t}: {have[t]:.1f} < BC {bc[t]:.1f} − {BC_MARGIN:g}")
            x = exploit.get(v, {}).get(t)
            if x is not None and x > EXPLOITATION_LIMIT:
                why.append(f"{t}: M − E = {x:+.1f}")
        scores = [have[t] for t in tasks if t in have]
        rows.append({"variant": v, "baseline": base, "missing": missing, "eligible": not why and not missing,
                     "why_not": why, "wins": wins, "mean": sum(scores) / len(scores) if scores else None,
                     "trending": sum(1 for t in tasks if trend.get(v, {}).get(t)),
                     "crn": not v.endswith("_nocrn"), "sgd": base == SGD_BASELINE,
                     "left_out": v in left_out})
        if v in left_out:
            rows[-1]["eligible"] = False
        complete &= not missing or bool(why) or v in left_out
    eligible = [r for r in rows if r["eligible"]]
    eligible.sort(key=lambda r: (-r["wins"], -round(r["mean"], 6), -r["trending"], not r["crn"], not r["sgd"]))
    return {"complete": complete, "rows": rows, "ranking": [r["variant"] for r in eligible] if complete else []}


#: round 2 of the study (docs/results_preamble.md, "Study, round 2"), in its rule B's tie-break order
ROUND2_VARIANTS = ("bies_con_sgd_med", "bies_con_sgd_d3", "bies_con_sgd_med_d3")
#: rule C: the held-out gain over the default that a round-2 variant needs to replace it
ROUND2_GAIN = 1.0


def select_round2(finals: dict[str, dict[str, float]], bc: dict[str, float], exploit: dict[str, dict[str, float]],
                  tasks: list[str]) -> dict:
    """Round 2's rules A and B on seed 0: :func:`select`'s eligibility (rule A is round 1's rule 1) and wins over
    ``es_wp_sgd_decay``, ranked by wins, then mean final score, then ``_med`` over not, then δ = 1 over δ = 3
    (:data:`ROUND2_VARIANTS`' order). Returns :func:`select`'s dict with ``ranking`` in this order.

    >>> f = {"bies_con_sgd_med": {"t": 50.0}, "bies_con_sgd_d3": {"t": 50.0}, "bies_con_sgd_med_d3": {"t": 20.0},
    ...      "es_wp_sgd_decay": {"t": 40.0}}
    >>> select_round2(f, {"t": 30.0}, {}, ["t"])["ranking"]  # med_d3 below BC - 2: out; a tie: _med first
    ['bies_con_sgd_med', 'bies_con_sgd_d3']
    """
    out = select(finals, bc, exploit, {}, tasks, list(ROUND2_VARIANTS))
    eligible = [r for r in out["rows"] if r["eligible"]]
    eligible.sort(key=lambda r: (-r["wins"], -round(r["mean"], 6), ROUND2_VARIANTS.index(r["variant"])))
    return {**out, "ranking": [r["variant"] for r in eligible] if out["complete"] else []}


def round2_decision(finals: "Scores", variant: str | None, default: str, tasks: list[str],
                    seeds: tuple[int, ...] = HELD_OUT_SEEDS) -> dict:
    """Round 2's rule C: ``variant``'s and ``default``'s mean final scores over ``tasks`` × ``seeds``; the variant
    replaces the default only if its mean is at least :data:`ROUND2_GAIN` higher, and only once every
    ``(task, seed)`` has both runs.

    >>> f = {s: {"v": {"t": v}, "d": {"t": 49.0}} for s, v in ((1, 49.5), (2, 51.5))}
    >>> round2_decision(f, "v", "d", ["t"])["replace"], round2_decision(f, "v", "d", ["t"], seeds=(1,))["replace"]
    (True, False)
    >>> del f[2]["v"]; out = round2_decision(f, "v", "d", ["t"]); out["decided"], out["missing"]
    (False, [('v', 't', 2)])
    """
    means, missing = {}, []
    for c in (variant, default):
        if c is None:
            continue
        have = [finals[s][c][t] for t in tasks for s in seeds if t in finals.get(s, {}).get(c, {})]
        missing += [(c, t, s) for t in tasks for s in seeds if t not in finals.get(s, {}).get(c, {})]
        means[c] = _mean(have)
    done = variant is not None and not missing
    replace = done and means[variant] >= means[default] + ROUND2_GAIN
    return {"means": means, "missing": missing, "decided": done, "replace": replace}


Scores = dict[int, dict[str, dict[str, float]]]  # {seed: {config: {task: value}}}


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def held_out(finals: Scores, ranking: list[str], tasks: list[str], seeds: tuple[int, ...] = HELD_OUT_SEEDS) -> dict:
    """Rule 3: the top two of rule 2's ``ranking`` (``select``'s), each with its mean final score over ``tasks`` ×
    ``seeds``; the winner is the higher mean (a tie: rule 2's order, which no rule declares: say so where it
    decides), declared only when every ``(task, seed)`` has its four runs: both variants, their same-family ES
    w/p and BC (the note of 2026-12-25 00:55).

    Returns ``{"top_two", "means", "missing", "winner"}``; ``missing`` lists each config's absent
    ``(task, seed)`` (the two variants, their ES w/p and ``bc``); ``winner`` is ``None`` while any is missing or
    before rule 2 ranks.

    >>> f = {s: {"a_sgd": {"t": a}, "b_sgd": {"t": b}, "es_wp_sgd_decay": {"t": 1.0}, "bc": {"t": 0.0}}
    ...      for s, a, b in ((1, 50.0, 60.0), (2, 70.0, 40.0))}
    >>> out = held_out(f, ["b_sgd", "a_sgd", "c_sgd"], ["t"]); out["means"], out["winner"]
    ({'b_sgd': 50.0, 'a_sgd': 60.0}, 'a_sgd')
    >>> del f[2]["bc"]; out = held_out(f, ["b_sgd", "a_sgd"], ["t"]); out["winner"], out["missing"]["bc"]
    (None, [('t', 2)])
    """
    top = ranking[:2]
    companions = list(dict.fromkeys([*(same_family_baseline(None, v) for v in top), "bc"])) if top else []
    means, missing = {}, {}
    for v in [*top, *companions]:
        have = [(t, s) for t in tasks for s in seeds if t in finals.get(s, {}).get(v, {})]
        missing[v] = [(t, s) for t in tasks for s in seeds if (t, s) not in have]
        if v in top:
            means[v] = _mean([finals[s][v][t] for t, s in have])
    done = bool(top) and not any(missing.values())
    winner = max(top, key=lambda v: (means[v], -top.index(v))) if done else None
    return {"top_two": top, "means": means, "missing": missing, "winner": winner}


def held_out_data(runs: list[tuple[str, int, str, str | None, str | None]], configs: list[str],
                  seeds: tuple[int, ...] = HELD_OUT_SEEDS, edition: str = "v1") -> list[str]:
    """What stops rule 3 from reading the held-out runs: a run of ``configs`` on seeds ``seeds`` whose data is not
    of ``edition`` (rule 3 reads the second edition's S-MDPs), or a ``(task, seed)`` whose runs do not share one
    data digest (every method of a task and seed runs on the same S-MDP). ``runs``: ``(task, seed, config,
    data edition, data_digest)``, the edition as :func:`torchrl_bies.evaluation.results.edition_of` reads it from
    the dataset id; returns one line per problem (empty: none).

    >>> ok = [("t", 1, "a", "v1", "d1"), ("t", 1, "bc", "v1", "d1")]
    >>> held_out_data(ok, ["a", "bc"])
    []
    >>> held_out_data(ok + [("t", 1, "a", "v0", "d0")], ["a", "bc"])
    ['t seed 1: `a` on v0 data (not v1)', 't seed 1: data digests differ (d0, d1)']
    """
    problems, digests = [], {}
    for task, seed, config, data_edition, digest in runs:
        if seed not in seeds or config not in configs:
            continue
        if data_edition != edition:
            problems.append(f"{task} seed {seed}: `{config}` on {data_edition} data (not {edition})")
        digests.setdefault((task, seed), set()).add(str(digest))
    problems += [f"{t} seed {s}: data digests differ ({', '.join(sorted(d))})" for (t, s), d in digests.items()
                 if len(d) > 1]
    return problems


def acceptance(finals: Scores, exploit: Scores, trend: dict[int, dict[str, dict[str, bool | None]]], winner: str,
               tasks: list[str], seeds: tuple[int, ...] = ALL_SEEDS) -> dict:
    """Issue #50's acceptance for ``winner`` on the screening ``tasks`` over ``seeds`` (``finals[seed]["bc"]`` is BC's).

    Per task the means over the seeds that have the winner, its same-family ES w/p and BC; then the checks:
    ``beats`` (on the tasks other than :data:`GUARD`, the winner's mean above ES w/p's on ≥ :data:`MIN_WINS`),
    ``guard`` (on :data:`GUARD` at most :data:`GUARD_MARGIN` below ES w/p), ``above_bc`` (never below BC's mean),
    ``trends`` (its weight trends on at least half of the runs' tasks: a task counts when most of its seeds trend),
    ``no_collapse`` (no run with M − E > :data:`EXPLOITATION_LIMIT`; ``None`` while a run of the winner has no model
    score to read it from, listed in ``unscored``); ``complete`` when every (task, seed) has the
    three methods. Until then every check is ``None`` (not yet), except a collapse already seen (``no_collapse``
    False).

    >>> f = {s: {"w_sgd": {"a": 60.0, "hopper-medium": 90.0}, "es_wp_sgd_decay": {"a": 50.0, "hopper-medium": 91.0},
    ...          "bc": {"a": 10.0, "hopper-medium": 40.0}} for s in (0, 1, 2)}
    >>> out = acceptance(f, {}, {}, "w_sgd", ["a", "hopper-medium"])
    >>> out["wins"], out["guard"], out["above_bc"], out["complete"]
    (1, True, True, True)
    """
    base = same_family_baseline(None, winner)
    rows, collapsed, unscored = [], [], []
    for t in tasks:
        row = {"task": t}
        for name, algo in (("winner", winner), ("baseline", base), ("bc", "bc")):
            row[name] = _mean([finals[s][algo][t] for s in seeds if t in finals.get(s, {}).get(algo, {})])
            row[f"{name}_seeds"] = sum(1 for s in seeds if t in finals.get(s, {}).get(algo, {}))
        trends = [trend.get(s, {}).get(winner, {}).get(t) for s in seeds]
        trends = [x for x in trends if x is not None]
        row["trends"] = (sum(trends) > len(trends) / 2) if trends else None
        collapsed += [(t, s, x) for s in seeds if (x := exploit.get(s, {}).get(winner, {}).get(t)) is not None
                      and x > EXPLOITATION_LIMIT]
        unscored += [(t, s) for s in seeds if t in finals.get(s, {}).get(winner, {})
                     and exploit.get(s, {}).get(winner, {}).get(t) is None]
        rows.append(row)
    have = [r for r in rows if r["winner"] is not None and r["baseline"] is not None]
    others = [r for r in have if r["task"] != GUARD]
    wins = sum(1 for r in others if r["winner"] > r["baseline"])
    guard = next((r["winner"] >= r["baseline"] - GUARD_MARGIN for r in have if r["task"] == GUARD), None)
    bc_rows = [r for r in rows if r["winner"] is not None and r["bc"] is not None]
    trending = [r["trends"] for r in rows if r["trends"] is not None]
    complete = all(r[f"{n}_seeds"] == len(seeds) for r in rows for n in ("winner", "baseline", "bc"))
    if not complete:  # a verdict on part of the runs is none: the rows above show what there is
        return {"rows": rows, "baseline": base, "wins": wins, "of": len([t for t in tasks if t != GUARD]),
                "beats": None, "guard": None, "above_bc": None, "trends": None,
                "no_collapse": False if collapsed else None, "collapsed": collapsed, "unscored": unscored,
                "complete": False}
    return {"rows": rows, "baseline": base, "wins": wins, "of": len([t for t in tasks if t != GUARD]),
            "beats": wins >= MIN_WINS, "guard": guard, "above_bc": all(r["winner"] >= r["bc"] for r in bc_rows),
            "trends": sum(trending) >= len(tasks) / 2,
            "no_collapse": False if collapsed else None if unscored else True, "collapsed": collapsed,
            "unscored": unscored, "complete": True}


def linear_check(finals: dict[str, dict[int, float]], winner: str, seeds: tuple[int, ...] = ALL_SEEDS) -> dict:
    """The acceptance's noisy-linear item: ``finals[method][seed]`` on that dataset; the winner must end ≥ BC in
    the mean and on every seed. ``passes`` is ``None`` until both have every seed.

    >>> linear_check({"w": {0: 40.0, 1: 35.0, 2: 50.0}, "bc": {0: 36.0, 1: 36.0, 2: 36.0}}, "w")["passes"]
    False
    """
    w, bc = finals.get(winner, {}), finals.get("bc", {})
    complete = all(s in w and s in bc for s in seeds)
    every = all(w[s] >= bc[s] for s in seeds) if complete else None
    mean = (sum(w[s] for s in seeds) >= sum(bc[s] for s in seeds)) if complete else None
    return {"winner": {s: w.get(s) for s in seeds}, "bc": {s: bc.get(s) for s in seeds}, "mean_ok": mean,
            "every_seed_ok": every, "passes": (mean and every) if complete else None}
