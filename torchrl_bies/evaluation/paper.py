"""The paper's Tables 2, 3 and 4 and what holds of its claims, from the project's runs.

:data:`PAPER_TABLES` is each table's tasks and methods; :func:`paper_table` writes one in the
paper's layout, every task a row even without runs (``– (0)``), next to the paper's published
numbers (:func:`load_paper_numbers`); :func:`claims_table` counts the tasks where each of
:data:`PAPER_CLAIMS` holds (:func:`claim_verdict`), with :func:`verdicts_table` for any list of claims
(also :data:`OPTIMISER_ABLATION`'s, the ablation of "BiES ≫ ES w/p"). A method's runs per seed come from
:func:`seed_runs`, which also takes the runs archived under a name of the same configuration
(:data:`SAME_AS`). :func:`as_columns` puts the runs of another name in a column (the second edition's
``bies`` column from the trade-off study's winner, ``es_wp`` from its same-family ES w/p).

Example:
    >>> runs = [{"env": "hopper", "level": "medium", "algo": a, "seed": 0, "final_score": v}
    ...         for a, v in (("bies", 90.0), ("bc", 40.0))]
    >>> seed_scores(runs, "hopper", "medium", "bies")
    [90.0]
"""
from __future__ import annotations

import csv
from pathlib import Path

from torchrl_bies.evaluation.results import mean_std, seeds_cell

__all__ = ["PAPER_TABLES", "PAPER_COLUMNS", "SAME_AS", "as_columns", "seed_runs", "seed_scores", "PAPER_METHODS", "load_paper_numbers",
           "paper_table", "PAPER_REFERENCE", "PAPER_CLAIMS", "claim_verdict", "PROJECT_METHODS", "claims_table",
           "verdicts_table", "mopo_budget_text",
           "OPTIMISER_ABLATION"]

_ENVS3 = ("halfcheetah", "hopper", "walker2d")
#: the paper's tables: ``title -> (tasks as (env, level), methods)``
PAPER_TABLES = {
    "Table 2: the 12 D4RL-style tasks": (
        [(e, lv) for lv in ("random", "medium", "medium-replay", "medium-expert") for e in _ENVS3],
        ["bc", "bies", "bies_k500", "es_wp", "bies_no_bc", "como_cma_es", "mopo"]),
    "Table 3: BiES vs ES w/p on hopper and walker2d": (
        [(e, lv) for e in ("hopper", "walker2d") for lv in ("random", "medium", "medium-replay", "medium-expert",
                                                              "mixed")], ["bies", "es_wp"]),
    "Table 4: BC initialisation, with vs without": (
        [(e, lv) for lv in ("random", "medium", "medium-replay", "medium-expert", "mixed") for e in _ENVS3],
        ["bies", "bies_no_bc"]),
}


#: the published columns each table shows beside ours (``paper: <method>``): Table 2's are the paper's Table 2
#: (BiES at k = 1–1000 and 1–500, MOPO at its own and at 500 steps, COMO-CMA-ES, MBPO, BEAR, BRAC-v, BCO), Table 3
#: adds ES w/p, Table 4 BiES without BC
PAPER_COLUMNS = {
    "Table 2: the 12 D4RL-style tasks": ("bies", "bies_k500", "mopo", "mopo_k500", "como_cma_es", "mbpo", "bear",
                                         "brac_v", "bco"),
    "Table 3: BiES vs ES w/p on hopper and walker2d": ("bies", "es_wp"),
    "Table 4: BC initialisation, with vs without": ("bies", "bies_no_bc"),
}


def as_columns(runs: list[dict], columns: dict[str, str]) -> list[dict]:
    """The runs with each run archived as ``columns[c]`` shown as column ``c`` (its ``algo`` renamed; the name
    it was made under kept as ``archived_as``), e.g. ``{"bies": "bies_con_sgd", "es_wp": "es_wp_sgd_decay"}``.

    Raises ValueError where any run is under a mapped column's own name or a name of its configuration
    (:data:`SAME_AS`): the column would hold two configurations, on one task or across tasks. Also where two
    columns take the same name.

    >>> runs = [{"env": "hopper", "level": "medium", "algo": "bies_con_sgd", "seed": 0, "final_score": 90.0}]
    >>> [(r["algo"], r["archived_as"]) for r in as_columns(runs, {"bies": "bies_con_sgd"})]
    [('bies', 'bies_con_sgd')]
    """
    if len(set(columns.values())) < len(columns):
        raise ValueError(f"two columns take the same runs: {columns}")
    for column, name in columns.items():
        own = {column, *SAME_AS.get(column, ())} - {name}
        if clash := sorted({f"{r['env']}-{r['level']} {r['algo']}" for r in runs if r["algo"] in own}):
            raise ValueError(f"the column {column}={name} would also hold runs made as {column} ({clash[0]}"
                             + (f" and {len(clash) - 1} more" if len(clash) > 1 else "") + "), another "
                             "configuration: give the folders without them")
    source = {name: column for column, name in columns.items()}
    return [{**r, "algo": source[r["algo"]], "archived_as": r["algo"]} if r["algo"] in source else r for r in runs]


#: runs archived under another name with exactly the configuration of a method: the α study's winner became the first
#: edition's ``algo=bies`` (the same config values, checked when it did), so its study runs are ``bies`` runs in that
#: edition's tables (``docs/results_runs``). The trade-off study's winner, ``bies_con_sgd``, is ``algo=bies`` since
#: issue #50 (tests/test_builders.py checks it); it is not listed here, where it would merge two configurations in
#: the first edition's archive: the second edition runs it as ``bies``, and ``--column bies=bies_con_sgd``
#: (:func:`as_columns`) shows runs made under its study name
SAME_AS = {"bies": ("bies_ars_alive_sgd",)}


def seed_runs(runs: list[dict], env: str, level: str, method: str) -> dict:
    """``{seed: run}`` of ``method`` on ``env-level``, one run per seed: the method's own run first, then a run
    of the same configuration (:data:`SAME_AS`)."""
    by_seed = {}
    for r in sorted((r for r in runs if (r["env"], r["level"]) == (env, level)
                     and (r["algo"] == method or r["algo"] in SAME_AS.get(method, ()))),
                    key=lambda r: r["algo"] != method):
        by_seed.setdefault(r.get("seed"), r)
    return by_seed


def seed_scores(runs: list[dict], env: str, level: str, method: str) -> list[float]:
    """Final scores of ``method`` on ``env-level``, one per seed (:func:`seed_runs`)."""
    return [float(r["final_score"]) for r in seed_runs(runs, env, level, method).values()]


#: the methods whose published numbers a paper table shows next to ours (columns ``paper: <method>``) by
#: default (a table of :data:`PAPER_COLUMNS` shows its own)
PAPER_METHODS = ("bies", "bies_k500", "es_wp", "bies_no_bc", "mopo", "como_cma_es")
#: the paper's own baselines of Table 2 that no method of ours runs: MOPO at 500 steps (its setting), MBPO,
#: BEAR, BRAC-v and BCO
PAPER_REFERENCE = ("mopo_k500", "mbpo", "bear", "brac_v", "bco")


def load_paper_numbers(path: str | Path) -> dict:
    """The paper's published numbers, typed once into a CSV with the header
    ``env,level,method,mean,std,source``: ``{(env, level, method): (mean, std)}``. ``std`` may be empty;
    ``source`` names the table of the paper each number comes from (it must not be empty).

    >>> import tempfile
    >>> f = Path(tempfile.mkdtemp()) / "paper.csv"
    >>> _ = f.write_text("env,level,method,mean,std,source\\nhopper,medium,bies,50.0,2.5,Table 2\\n")
    >>> load_paper_numbers(f)
    {('hopper', 'medium', 'bies'): (50.0, 2.5)}
    """
    numbers = {}
    with open(path) as f:
        reader = csv.DictReader(f)
        missing = {"env", "level", "method", "mean", "std", "source"} - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(sorted(missing))} "
                             "(header: env,level,method,mean,std,source)")
        for line, row in enumerate(reader, start=2):
            if not row["source"].strip():
                raise ValueError(f"{path}, line {line}: a published number needs its source (the paper's table)")
            numbers[(row["env"], row["level"], row["method"])] = (
                float(row["mean"]), float(row["std"]) if row["std"].strip() else None)
    return numbers


def paper_table(runs: list[dict], tasks, methods, paper: dict | None = None, reference: tuple = (),
                published: tuple | None = None) -> str:
    """Markdown in a paper table's layout: one row per task in ``tasks`` (even those without runs), the
    dataset it used and its behaviour score (each value, where its runs saw more than one regeneration of
    the dataset: a dataset regenerates bit for bit only on the same CPU model and library versions), then
    one column per method, each cell ``mean ± std (n)``
    of the final normalised score; ``– (0)`` where a cell has no run yet, so no cell is dropped silently.
    With ``paper`` (:func:`load_paper_numbers`), a column ``paper: <m>`` per method of :data:`PAPER_METHODS`
    that is in ``methods`` follows, ``–`` where the paper's number was not transcribed; then one per method of
    ``reference`` (the paper's own baselines, :data:`PAPER_REFERENCE`) that the paper reports on these tasks.
    ``published`` (a table's :data:`PAPER_COLUMNS`) replaces both: exactly those columns, each where the paper
    reports it on these tasks.

    >>> print(paper_table([{"env": "hopper", "level": "medium", "algo": "bies", "final_score": 50.0,
    ...                     "dataset": "d/hopper/medium-v0", "dataset_score": 45.1}],
    ...                   [("hopper", "medium"), ("hopper", "random")], ["bies"],
    ...                   paper={("hopper", "medium", "bies"): (60.0, 3.0)}))
    | task | dataset | behaviour score | bies | paper: bies |
    |---|---|---:|---:|---:|
    | hopper-medium | d/hopper/medium-v0 | 45.1 | 50.0 (1) | 60.0 ± 3.0 |
    | hopper-random | – | – | – (0) | – |
    """
    if published is not None:
        published = [m for m in published if paper and any((e, lv, m) in paper for e, lv in tasks)]
    else:
        published = [m for m in PAPER_METHODS if m in methods] if paper is not None else []
        published += [m for m in reference if paper and any((e, lv, m) in paper for e, lv in tasks)]
    md = ["| task | dataset | behaviour score | " + " | ".join([*methods, *(f"paper: {m}" for m in published)]) + " |",
          "|---|---|---:|" + "---:|" * (len(methods) + len(published))]
    for env, level in tasks:
        rs = [r for r in runs if (r["env"], r["level"]) == (env, level)]
        datasets = sorted({r.get("dataset") for r in rs if r.get("dataset")})
        # one score per regeneration of the dataset its runs saw (by data digest; runs from before it, by score)
        seen = {r.get("data_digest") or float(r["dataset_score"]): float(r["dataset_score"])
                for r in rs if r.get("dataset_score") is not None}
        behaviour = " / ".join(dict.fromkeys(f"{score:.1f}" for score in sorted(seen.values()))) or "–"
        if len(seen) > 1:  # regenerated on another CPU model or library version
            behaviour += f" ({len(seen)} regenerations)"
        cells = []
        for m in methods:
            cells.append(seeds_cell(seed_scores(rs, env, level, m)))
        for m in published:
            mean, std = paper.get((env, level, m), (None, None))
            cells.append("–" if mean is None else f"{mean:.1f}" + ("" if std is None else f" ± {std:.1f}"))
        md.append(f"| {env}-{level} | {', '.join(datasets) or '–'} | "
                  f"{behaviour} | " + " | ".join(cells) + " |")
    return "\n".join(md)


#: the paper's claims, each ``(claim, method, baseline, strict, tasks)``: ``strict`` claims (≫) hold where the
#: method's mean beats the baseline's by more than the larger seed std (beyond the seed spread), the others (≥)
#: where its mean is at least the baseline's
PAPER_CLAIMS = (
    ("BiES ≥ BC (Table 2)", "bies", "bc", False, PAPER_TABLES["Table 2: the 12 D4RL-style tasks"][0]),
    ("BiES ≫ ES w/p on hopper and walker2d (Table 3)", "bies", "es_wp", True,
     PAPER_TABLES["Table 3: BiES vs ES w/p on hopper and walker2d"][0]),
    ("BC initialisation ≫ none (Table 4)", "bies", "bies_no_bc", True,
     PAPER_TABLES["Table 4: BC initialisation, with vs without"][0]),
)


#: the ablation of "BiES ≫ ES w/p" (docs/results_preamble.md, "Ablation: ES w/p with the default's optimiser"):
#: ES w/p's objective stepped like the default BiES, on the five tasks of Table 3 its protocol runs; ``claim`` is
#: ``(claim, method, baseline, strict, tasks)`` as in :data:`PAPER_CLAIMS`, ``methods`` the columns of its table
OPTIMISER_ABLATION = {
    "claim": ("BiES ≫ ES w/p with the default's optimiser (hopper and walker2d)", "bies", "es_wp_sgd", True,
              [("hopper", "random"), ("hopper", "medium"), ("walker2d", "medium"), ("hopper", "medium-replay"),
               ("walker2d", "medium-replay")]),
    "methods": ["bies", "es_wp", "es_wp_sgd"],
}


def claim_verdict(method: list[float], baseline: list[float], strict: bool) -> str:
    """``holds``, ``within spread`` (a strict claim whose mean is ahead but not by more than the larger seed
    std), ``one seed`` (a strict claim ahead where neither side has two seeds, so there is no spread to
    measure the lead against), ``fails`` or ``missing`` (a side without runs).

    >>> claim_verdict([90.0, 92.0], [40.0, 44.0], strict=True), claim_verdict([50.0, 60.0], [52.0], strict=True)
    ('holds', 'within spread')
    >>> claim_verdict([36.3], [32.9], strict=True), claim_verdict([36.3], [87.1], strict=True)
    ('one seed', 'fails')
    >>> claim_verdict([30.0], [35.0], strict=False), claim_verdict([], [35.0], strict=False)
    ('fails', 'missing')
    """
    if not method or not baseline:
        return "missing"
    (m, sm), (b, sb) = mean_std(method), mean_std(baseline)
    if not strict:
        return "holds" if m >= b else "fails"
    if m <= b:
        return "fails"
    if max(len(method), len(baseline)) < 2:
        return "one seed"
    return "holds" if m - b > max(sm, sb) else "within spread"


#: the methods every Table-2 task runs (issue #9); the medium-only baselines (COMO-CMA-ES, MOPO) are not among them
PROJECT_METHODS = ("bc", "bies", "es_wp", "bies_no_bc")


def _best_mean(runs: list[dict], covered: list, methods) -> str:
    """``"m1 x.x, m2 y.y, ...; BiES is <place>"``: the mean over ``covered`` tasks of each method's mean."""
    means = {m: sum(mean_std(seed_scores(runs, e, lv, m))[0] for e, lv in covered) / len(covered)
             for m in methods}
    ranked = sorted(means, key=means.get, reverse=True)
    place = "first" if ranked[0] == "bies" else f"#{ranked.index('bies') + 1} of {len(ranked)}"
    return ", ".join(f"{m} {means[m]:.1f}" for m in ranked) + f"; BiES is {place}"


def verdicts_table(runs: list[dict], claims) -> str:
    """Markdown: for each claim ``(claim, method, baseline, strict, tasks)``, on how many of its tasks it
    holds, is ahead within the seed spread, is ahead on one seed only, fails, or has no runs yet
    (:func:`claim_verdict`), and the tasks where it does not hold (method vs baseline mean, seeds).

    >>> runs = [{"env": "hopper", "level": "medium", "algo": a, "seed": s, "final_score": v}
    ...         for a, s, v in (("bies", 0, 90.0), ("bies", 1, 80.0), ("es_wp", 0, 95.0))]
    >>> print(verdicts_table(runs, [("a ≫ b", "bies", "es_wp", True, [("hopper", "medium")])]).splitlines()[2])
    | a ≫ b | 0 | 0 | 0 | 1 | 0 | hopper-medium 85.0 vs 95.0 (2/1) |
    """
    md = ["| claim | holds | within spread | ahead, one seed | fails | no runs | "
          "where it does not hold (method vs baseline, seeds) |",
          "|---|---:|---:|---:|---:|---:|---|"]
    for claim, method, baseline, strict, tasks in claims:
        counts, where = dict.fromkeys(("holds", "within spread", "one seed", "fails", "missing"), 0), []
        for env, level in tasks:
            a, b = seed_scores(runs, env, level, method), seed_scores(runs, env, level, baseline)
            verdict = claim_verdict(a, b, strict)
            counts[verdict] += 1
            if verdict in ("fails", "within spread", "one seed"):
                where.append(f"{env}-{level} {mean_std(a)[0]:.1f} vs {mean_std(b)[0]:.1f} ({len(a)}/{len(b)})"
                             + ("" if verdict == "fails" else f" ({verdict})"))
        md.append(f"| {claim} | {counts['holds']} | {counts['within spread']} | {counts['one seed']} | "
                  f"{counts['fails']} | {counts['missing']} | {'; '.join(where) or '–'} |")
    return "\n".join(md)


def claims_table(runs: list[dict]) -> str:
    """Markdown: for each of the paper's claims (:data:`PAPER_CLAIMS`), on how many of its tasks it holds,
    is ahead within the seed spread, is ahead on one seed only (no spread to judge a ≫ claim by), fails, or
    has no runs yet, and the tasks where it does not hold (method vs baseline mean, seeds); then the paper's
    "best mean over the 12 tasks" twice: over the tasks with BiES runs (the methods with runs on all of
    them), and over the tasks where every one of :data:`PROJECT_METHODS` has runs.

    >>> runs = [{"env": "hopper", "level": "medium", "algo": a, "seed": 0, "final_score": v}
    ...         for a, v in (("bies", 90.0), ("bc", 40.0), ("es_wp", 95.0))]
    >>> print(claims_table(runs).splitlines()[2])
    | BiES ≥ BC (Table 2) | 1 | 0 | 0 | 0 | 11 | – |
    """
    md = [verdicts_table(runs, PAPER_CLAIMS)]
    tasks, methods = PAPER_TABLES["Table 2: the 12 D4RL-style tasks"]
    covered = [(e, lv) for e, lv in tasks if seed_scores(runs, e, lv, "bies")]
    compared = [m for m in methods if covered and all(seed_scores(runs, e, lv, m) for e, lv in covered)]
    if covered and len(compared) < 2:
        md.append(f"\nBest mean over the 12 tasks (Table 2): no other method has runs on every one of the "
                  f"{len(covered)} task(s) with BiES runs.")
    elif covered:
        left_out = [m for m in methods if m not in compared]
        md.append(f"\nBest mean over the 12 tasks (Table 2), over the {len(covered)} task(s) with BiES runs "
                  f"({', '.join(f'{e}-{lv}' for e, lv in covered)}): " + _best_mean(runs, covered, compared)
                  + (f" (left out, without runs on all of them: {', '.join(left_out)})" if left_out else "") + ".")
    else:
        md.append("\nBest mean over the 12 tasks (Table 2): no task has BiES runs yet.")
    full = [(e, lv) for e, lv in tasks if all(seed_scores(runs, e, lv, m) for m in PROJECT_METHODS)]
    if full and full != covered:
        md.append(f"\nOver the {len(full)} task(s) where every one of {', '.join(PROJECT_METHODS)} has runs "
                  f"({', '.join(f'{e}-{lv}' for e, lv in full)}): " + _best_mean(runs, full, PROJECT_METHODS) + ".")
    return "\n".join(md)


def mopo_budget_text(runs: list[dict]) -> str:
    """One line per MOPO/MBPO budget the runs used (from their summaries' ``budget``), as a fraction of MOPO's
    own, with the tasks that used it; runs that record none are counted as such. Empty without such runs.

    >>> b = {"epochs": 30, "steps_per_epoch": 1000, "rollout_batch": 2000, "sac_fraction": 0.03,
    ...      "rollout_fraction": 0.04}
    >>> print(mopo_budget_text([{"algo": "mopo", "env": "hopper", "level": "medium", "budget": b},
    ...                         {"algo": "mopo", "env": "walker2d", "level": "medium"}]))
    MOPO's budget: 30 epochs × 1,000 SAC updates, 3 % of MOPO's own; 2,000 branched rollouts per round, 4 % of its own (mopo on hopper-medium). 1 run records no budget (run before summaries did).
    """
    mine = [r for r in runs if r["algo"] in ("mopo", "mbpo")]
    if not mine:
        return ""
    by, unrecorded = {}, 0
    for r in mine:
        b = r.get("budget")
        if not b:
            unrecorded += 1
            continue
        key = (b["epochs"], b["steps_per_epoch"], b["rollout_batch"], b["sac_fraction"], b["rollout_fraction"])
        by.setdefault(key, set()).add(f"{r['algo']} on {r['env']}-{r['level']}")
    parts = [f"{e} epochs × {s:,} SAC updates, {100 * fs:.3g} % of MOPO's own; {rb:,} branched rollouts per round, "
             f"{100 * fr:.3g} % of its own ({', '.join(sorted(where))})" for (e, s, rb, fs, fr), where in by.items()]
    text = ("MOPO's budget: " + "; ".join(parts) + "." if parts else "")
    if unrecorded:
        text += (" " if text else "") + (f"{unrecorded} run{'s' if unrecorded > 1 else ''} record{'' if unrecorded > 1 else 's'} "
                                         "no budget (run before summaries did).")
    return text
