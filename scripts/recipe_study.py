"""Rounds 3 and 4 of docs/smdp_budget.md: S-MDP recipes judged by open-loop MSE and BiES's final score.

    python scripts/recipe_study.py                              # print round 3's tables and verdict
    python scripts/recipe_study.py --out docs/smdp_budget.md    # and rewrite its "Results, round 3" section
    python scripts/recipe_study.py --round 4 --out docs/smdp_budget.md   # round 4 (the bfloat16 step, B)

Reads, for ``<env>-medium`` seeds 0-2 (``torchrl_bies.evaluation.recipe``): the S-MDP reports
(``examples/sweep.py --smdp-reports`` layout, ``<task>-seed<k>.json``) of the reference (``--reports``,
default docs/smdp_v1) and of each candidate (``docs/smdp_v1_<name>``), and the archived ``algo=bies`` runs
on them (``--runs``/<recipe>, default docs/recipe_runs/{reference,S10,S20} or {reference,B}). The commands
that make them are in docs/smdp_budget.md, rounds 3 and 4.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from torchrl_bies.data.card import replace_section  # noqa: E402
from torchrl_bies.evaluation.recipe import ENVS, ROUNDS, SEEDS, EnvRecord, judge  # noqa: E402
from torchrl_bies.evaluation.results import collect_runs  # noqa: E402

HEADING = "## Results, round {}"
#: the reference recipe's budget (``model/default.yaml``)
REFERENCE_STEPS = 155_480


def _open_loop(reports: Path, env: str, budget: int | None) -> list[float]:
    """The 100-step open-loop MSE of each declared seed's S-MDP report, in seed order (missing ones left out);
    a report of another budget than the recipe's is refused."""
    out = []
    for seed in SEEDS:
        path = reports / f"{env}-medium-seed{seed}.json"
        if not path.is_file():
            continue
        report = json.loads(path.read_text())
        if budget is not None and report.get("max_gradient_steps") not in (None, budget):
            raise SystemExit(f"error: {path} is an S-MDP of max_gradient_steps={report['max_gradient_steps']}, "
                             f"not the recipe's {budget}")
        measured = (report.get("open_loop") or {}).get("mse") or {}
        if "100" in measured:  # null: a non-finite MSE (strict JSON), which fails test (a)
            out.append(math.inf if measured["100"] is None else float(measured["100"]))
    return out


def _runs(folder: Path, env: str) -> tuple[list[float], list[float]]:
    """``(final scores, BC starts)`` of the ``algo=bies`` runs on ``<env>-medium``, one per declared seed."""
    if not folder.is_dir() or not any(folder.rglob("summary.json")):
        return [], []
    runs = [r for r in collect_runs([folder]) if r["env"] == env and r["level"] == "medium" and r["algo"] == "bies"
            and int(r["seed"]) in SEEDS]
    seeds = [int(r["seed"]) for r in runs]
    if len(set(seeds)) != len(seeds) or len({r.get("config_key") for r in runs}) > 1:
        raise SystemExit(f"error: {folder} holds runs of more than one config for {env}-medium "
                         f"({', '.join(r['path'] for r in runs)}): keep one per seed")
    runs.sort(key=lambda r: int(r["seed"]))
    if any(r.get("initial_score") is None for r in runs):
        raise SystemExit(f"error: a run under {folder} records no BC start (initial_score): the rule's test (c) "
                         f"needs it")
    # a null final score is a non-finite one (strict JSON): the worst, never a missing seed
    return ([-math.inf if r.get("final_score") is None else float(r["final_score"]) for r in runs],
            [float(r["initial_score"]) for r in runs])


def _cell(xs: list[float], fmt: str) -> str:
    if not xs:
        return "–"
    if len(xs) == 1:
        return f"{fmt.format(xs[0])} (1)"
    if not all(math.isfinite(x) for x in xs):  # no mean ± std of a diverged seed: every seed as it is
        return "seeds " + ", ".join(fmt.format(x) for x in xs) + f" ({len(xs)})"
    return f"{fmt.format(statistics.fmean(xs))} ± {fmt.format(statistics.stdev(xs))} ({len(xs)})"


def _flag(x) -> str:
    return "–" if x is None else ("yes" if x else "no")


def machines_differ(folders: dict[str, Path]) -> list[str]:
    """One line per (env, seed) whose reference and candidate S-MDPs were trained on machines of different names
    (another CPU's rounding, or MKL's code path, on one side of the comparison).

    >>> import tempfile; d = Path(tempfile.mkdtemp())
    >>> for name, m in (("ref", "Xeon"), ("ref_S20", "EPYC")):
    ...     (d / name).mkdir(); _ = (d / name / "hopper-medium-seed0.json").write_text(json.dumps({"machine": m}))
    >>> machines_differ({"reference": d / "ref", "S20": d / "ref_S20"})
    ['hopper seed 0: reference on Xeon, S20 on EPYC']
    """
    lines = []
    for env in ENVS:
        for seed in SEEDS:
            named = {}
            for name, folder in folders.items():
                path = folder / f"{env}-medium-seed{seed}.json"
                if path.is_file():
                    named[name] = json.loads(path.read_text()).get("machine")
            ref = named.pop("reference", None)
            lines += [f"{env} seed {seed}: reference on {ref}, {name} on {m}" for name, m in named.items()
                      if ref is not None and m != ref]
    return lines


def render(out: dict, records: dict, candidates: dict[str, int], heading: str, differ: list[str] = ()) -> str:
    lines = [heading, "", "Generated by `scripts/recipe_study.py` (mean ± sample std (seeds); tol: the rule's "
             "2·√(s_ref²/n + s_C²/n)).", ""]
    lines += ["| env | recipe | open-loop 100-step MSE | BiES final | BC start | open-loop ok (tol) | BiES ok (tol) "
              "| every seed > BC | passes |", "|---|---|---:|---:|---:|---|---|---|---|"]
    for env in ENVS:
        ref = records["reference"][env]
        lines.append(f"| {env} | reference | {_cell(ref.open_loop, '{:.3g}')} | {_cell(ref.final, '{:.1f}')} | "
                     f"{_cell(ref.bc, '{:.1f}')} | | | | |")
        for name in candidates:
            v, c = out["envs"][name][env], records[name][env]
            tol_o = "" if v["open_loop_tol"] is None else f" ({v['open_loop_tol']:.3g})"
            tol_f = "" if v["final_tol"] is None else f" ({v['final_tol']:.1f})"
            lines.append(f"| {env} | {name} ({candidates[name]:,} steps) | {_cell(c.open_loop, '{:.3g}')} | "
                         f"{_cell(c.final, '{:.1f}')} | {_cell(c.bc, '{:.1f}')} | {_flag(v['open_loop_ok'])}{tol_o} | "
                         f"{_flag(v['final_ok'])}{tol_f} | {_flag(v['above_bc'])} | {_flag(v['passes'])} |")
    lines.append("")
    if differ:
        lines += ["Trained on different machines (the comparison also carries their rounding):", "",
                  *(f"- {d}" for d in differ), ""]
    if not out["decided"]:
        lines.append("Not decided yet: " + ", ".join(f"{n} {_flag(p) if p is not None else 'incomplete'}"
                                                     for n, p in out["passes"].items()) + ".")
    elif out["adopted"]:
        lines.append(f"**{out['adopted']} passes** and is adopted (rule 3).")
    else:
        lines.append("**No candidate passes; the reference recipe stays.**")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reports", type=Path, default=REPO / "docs" / "smdp_v1", help="the reference's reports")
    parser.add_argument("--runs", type=Path, default=REPO / "docs" / "recipe_runs")
    parser.add_argument("--round", type=int, default=3, choices=sorted(ROUNDS))
    parser.add_argument("--out", type=Path, default=None, help="rewrite this file's results section of the round")
    args = parser.parse_args()
    candidates, heading = ROUNDS[args.round], HEADING.format(args.round)
    folders = {"reference": args.reports, **{n: args.reports.with_name(f"{args.reports.name}_{n}") for n in candidates}}
    records = {}
    for name, reports in folders.items():
        records[name] = {}
        for env in ENVS:
            final, bc = _runs(args.runs / name, env)
            budget = candidates.get(name, REFERENCE_STEPS)
            records[name][env] = EnvRecord(open_loop=_open_loop(reports, env, budget), final=final, bc=bc)
    text = render(judge(records, candidates), records, candidates, heading, machines_differ(folders))
    print(text)
    if args.out is not None:
        # the section replaced where it is, else appended (``before`` is then absent too)
        args.out.write_text(replace_section(args.out.read_text(), heading, text, before=heading).rstrip("\n") + "\n")


if __name__ == "__main__":
    main()
