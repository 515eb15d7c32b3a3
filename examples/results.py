"""Paper-style results from run / multirun directories: Markdown + CSV table and PNG learning curves.

    python examples/results.py multirun/2026-12-12_10-00-00 outputs/ --out results/today

    python examples/results.py docs/results_runs --out docs/results.md --preamble docs/results_preamble.md

Writes into the folder ``--out``: ``results.md`` (the score table, a per-method details table: start/final/best
score, model return, α, stage wall times, and α's range and interquartile range per run), ``results.csv``,
``results_curves/<env>-<level>.png`` and the paper's Figure 2 per task
(``results_curves/figure2_<env>-<level>.png``: E, M and the model's accuracy A of ``--figure2`` methods); an
``--out`` ending in ``.md`` names the Markdown file itself, the others beside it (``<name>.csv``,
``<name>_curves/``). Each row is a task and its dataset id, each column a method; a method run under more
than one configuration (its ``.hydra/config.yaml`` without seed, task and run-only keys) has a column per
configuration, ``<method>@<config key>``. A second run of one dataset, configuration and seed (a copied run
folder) is dropped with a warning naming both; the first found is kept.
With ``--smdp-reports`` (e.g. ``docs/smdp artifacts/smdp``) the paper's tables are followed by the S-MDPs behind
them: each trained S-MDP's machine, budget used and model error, and the runs made on it.
"""
from __future__ import annotations

import argparse
import csv
from pathlib import Path

from torchrl_bies.run_identity import group_config_key
from torchrl_bies.evaluation.diagnosis import diagnosis_table
from torchrl_bies.evaluation.paper import (OPTIMISER_ABLATION, PAPER_COLUMNS, PAPER_TABLES, SAME_AS, as_columns,
                                           claims_table, load_paper_numbers, mopo_budget_text, paper_table,
                                           verdicts_table)
from torchrl_bies.evaluation.results import (alpha_table, collect_runs, details_table, edition_of, method_labels,
                                             mixed_groups, plot_model_accuracy, plot_task_curves, results_table,
                                             safeguard_table)
from torchrl_bies.evaluation.smdp_reports import load_smdp_reports, smdp_table


SCORE_CELLS = "Final normalised score, mean ± std (seeds); a cell with one seed shows its score alone."


def columns_text(runs: list[dict], columns: dict[str, str]) -> str:
    """What the tables' method columns hold: each ``--column`` mapping, else the default and its alias.

    >>> columns_text([], {"bies": "bies_con_sgd", "es_wp": "es_wp_sgd_decay"})
    'Columns: `bies` holds the runs of `bies_con_sgd`, `es_wp` those of `es_wp_sgd_decay` (`--column`).'
    """
    if columns:
        (c0, n0), *rest = columns.items()
        return (f"Columns: `{c0}` holds the runs of `{n0}`" + "".join(f", `{c}` those of `{n}`" for c, n in rest)
                + " (`--column`).")
    present = {r["algo"] for r in runs}
    return ("`bies` is the default BiES of the commit each run was made at (`bies_mgda`'s configuration up to issue "
            "#50, `bies_con_sgd`'s since)" + "".join(
                f"; its cells include the runs of {', '.join(f'`{o}`' for o in others)}, which had exactly the first "
                "edition's configuration" for method, others in SAME_AS.items()
                if method == "bies" and present & set(others)) + ".")


def paper_tables(runs: list[dict], paper: dict, source: str, reports: list[dict] | None = None,
                 columns: dict[str, str] | None = None) -> str:
    """The "paper's tables" part of results.md: Tables 2-4 next to the published numbers (``paper``, from the
    file ``source``; each table's own :data:`PAPER_COLUMNS`), the S-MDPs behind them (with ``reports``,
    :func:`load_smdp_reports`), the claims' verdicts, the diagnostics per task and, once it has runs, the
    optimiser ablation. ``columns``: the ``--column`` mappings the runs were put in columns by (for the text)."""
    ours = {r["algo"] for r in runs}
    table2 = next(iter(PAPER_TABLES))
    not_run = [m for m in PAPER_COLUMNS[table2] if m not in ours]
    md = [f"The `paper: <method>` columns are the paper's published numbers from `{source}` ({len(paper)} "
          "transcribed from its Tables 2–4; `–`: not in the paper). They are on D4RL's datasets, ours on generated "
          "data: they orient, the comparisons between methods on the same data are the result. Table 2 shows the "
          "paper's Table 2 columns, Table 3 adds its ES w/p, Table 4 its BiES without BC"
          + (f"; of Table 2's, we did not run {', '.join(f'`{m}`' for m in not_run)}." if not_run else "."),
          columns_text(runs, columns or {})]
    md += [f"### {title}\n\n{SCORE_CELLS}\n\n" + paper_table(runs, tasks, methods, paper,
                                                             published=PAPER_COLUMNS[title])
           + (f"\n\n{budget}" if title == table2 and (budget := mopo_budget_text(runs)) else "")
           for title, (tasks, methods) in PAPER_TABLES.items()]
    if reports is not None:
        tasks = list(dict.fromkeys(t for tasks, _ in PAPER_TABLES.values() for t in tasks))
        named = list(dict.fromkeys(m for _, methods in PAPER_TABLES.values() for m in methods))
        md.append("### The S-MDPs behind the tables\n\nOne row per trained S-MDP, from its model-quality report "
                  "(`docs/smdp/`, or beside the stored ensemble in `artifacts/smdp/`), with the runs made on it "
                  "(their number; the tables' methods named, the others counted): same task and seed, and the same "
                  "data digest where both record one. Training s sums every piece of a resumed training; `–` where "
                  "the report predates the field (the machine also where none of its runs records it; "
                  "`artifacts/smdp/README.md` names each stored S-MDP's).\n\n"
                  + smdp_table(reports, runs, tasks, named))
    md.append("### What holds of the paper's claims\n\nPer claim, the tasks of its table where it holds, is ahead "
              "only within the seed spread (a ≫ claim whose mean leads by no more than the larger seed std), is ahead "
              "where neither side has two seeds (no spread to judge a ≫ claim by), fails, or has no runs on one side "
              "yet.\n\n" + claims_table(runs))
    md.append("### Diagnostics per task\n\nThe facts the claims text explains its verdicts with, mean over seeds "
              "(`torchrl_bies.evaluation.diagnosis`): the gain over the run's start (BC for the methods that start "
              "from it), best − final score (a late loss), the median over iterations of the cosine between BiES's "
              "two ES gradients, of its MGDA weight α and of the step ‖θ_{t+1} − θ_t‖ the optimiser took (– for runs "
              "from before it was logged), the model score minus the real score of the final θ (> 0: the S-MDP "
              "promises more than θ delivers), and the final θ's mean real episode length (on hopper and walker2d "
              "1000 means it never fell; halfcheetah's episodes always last 1000; – for runs from before it was "
              "logged).\n\n" + diagnosis_table(runs))
    claim, methods = OPTIMISER_ABLATION["claim"], OPTIMISER_ABLATION["methods"]
    _, _, baseline, _, ablated = claim
    if any(r["algo"] == baseline for r in runs):
        md.append("### Ablation: ES w/p with the default's optimiser\n\n`es_wp_sgd` is ES w/p's objective stepped "
                  "like the default BiES (SGD, lr 0.01, σ_R-scaled gradients; `es_wp`: Adam on the raw gradient); "
                  "protocol in the preamble. Final normalised score, mean ± std (seeds).\n\n"
                  + paper_table(runs, ablated, methods) + "\n\n" + verdicts_table(runs, [claim]) + "\n\n"
                  + diagnosis_table(runs, ablated, methods))
    return "\n\n".join(md)


def output_paths(out: str | Path) -> tuple[Path, str]:
    """``(folder, name)`` of what ``--out`` asks for: a folder, whose files are named ``results``; or, ending in
    ``.md``, the Markdown file itself (``docs/results.md``: the folder ``docs``, the name ``results``).

    >>> output_paths("sweeps/paper/results"), output_paths("docs/results.md")
    ((PosixPath('sweeps/paper/results'), 'results'), (PosixPath('docs'), 'results'))
    """
    out = Path(out)
    if out.suffix == ".md":
        return out.parent, out.stem
    if out.is_file():
        raise ValueError(f"--out {out} is a file: give a folder, or a Markdown file ending in .md")
    return out, "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dirs", nargs="+", help="run or multirun directories (searched recursively)")
    parser.add_argument("--out", default="results", help="output folder (results.md, results.csv, results_curves/ "
                        "in it), or the Markdown file, ending in .md (its .csv and _curves/ beside it)")
    parser.add_argument("--preamble", default=None,
                        help="a Markdown file put before the tables (title, commands, budgets)")
    parser.add_argument("--paper-tables", action="store_true", help="also write the paper's Tables 2-4 layout "
                        "(every task row, '– (0)' where runs are missing)")
    parser.add_argument("--paper-numbers", type=Path,
                        default=Path(__file__).resolve().parents[1] / "docs" / "paper_numbers.csv",
                        help="the paper's published numbers (env,level,method,mean,std,source), shown next to ours")
    parser.add_argument("--smdp-reports", nargs="+", type=Path, default=None, metavar="DIR",
                        help="folders of S-MDP reports (docs/smdp's *.json and every smdp_report.json below), "
                        "listed with the runs made on each under the paper's tables (needs --paper-tables)")
    parser.add_argument("--figure2", default="bies,bies_paper,es_wp",
                        help="comma-separated methods of the E/M/A plot (paper's Figure 2), per task")
    parser.add_argument("--column", nargs="+", default=[], metavar="COLUMN=NAME",
                        help="show the runs made as NAME in the column COLUMN, in every table and figure (e.g. "
                        "bies=bies_con_sgd es_wp=es_wp_sgd_decay bies_no_bc=bies_con_sgd_no_bc)")
    args = parser.parse_args()
    if args.smdp_reports and not args.paper_tables:
        parser.error("--smdp-reports lists the S-MDPs under the paper's tables: add --paper-tables")
    if bad := [c for c in args.column if c.count("=") != 1 or not all(c.split("="))]:
        parser.error(f"--column takes COLUMN=NAME, got {bad[0]!r}")
    columns = dict(c.split("=") for c in args.column)
    if len(columns) < len(args.column):
        parser.error(f"--column names a column twice: {' '.join(args.column)}")
    folder, name = output_paths(args.out)
    runs = as_columns(collect_runs(args.dirs, config_key=group_config_key), columns)
    editions = sorted({e for r in runs if (e := edition_of(r.get("dataset")))})
    if args.paper_tables and len(editions) > 1:
        raise ValueError(f"the paper's tables take one edition's data, and these runs used the project's datasets "
                         f"of versions {', '.join(editions)}: give the folders of one edition")
    if args.paper_tables and (mixed := mixed_groups(runs)):
        raise ValueError(f"the paper's tables take one dataset and configuration per task and method, and "
                         f"{mixed[0]}" + (f" (and {len(mixed) - 1} more)" if len(mixed) > 1 else "")
                         + ": give the folders of one, or leave out --paper-tables")
    reports = load_smdp_reports(args.smdp_reports) if args.smdp_reports else None  # before any plotting
    md, rows = results_table(runs)
    out_md, out_csv = folder / f"{name}.md", folder / f"{name}.csv"
    folder.mkdir(parents=True, exist_ok=True)
    preamble = Path(args.preamble).read_text().rstrip() + "\n\n" if args.preamble else ""
    curves = plot_task_curves(runs, folder / f"{name}_curves")
    for env, level in sorted({(r["env"], r["level"]) for r in runs}):
        fig2 = plot_model_accuracy(runs, env, level, args.figure2.split(","),
                                   folder / f"{name}_curves" / f"figure2_{env}-{level}.png")
        if fig2 is not None:
            curves.append(fig2)
    images = "\n".join(f"![{p.stem}]({p.relative_to(folder).as_posix()})" for p in curves)
    present = {r["algo"] for r in runs}
    aliases = "".join(f" `{method}` here lists only the runs made under that name; its runs under the name of "
                      f"the same configuration, {', '.join(f'`{o}`' for o in others if o in present)}, are in "
                      f"their own column, and the paper's tables below count both as `{method}`."
                      for method, others in SAME_AS.items() if present & set(others))
    configs = (" A method run under more than one configuration has a column per configuration, "
               "`<method>@<config key>`: the key hashes the run's `.hydra/config.yaml` without its seed, task and "
               "run-only keys; an archived run, which keeps no `.hydra/`, has the key its `summary.json` recorded "
               "(`@unrecorded`: neither, a run archived before summaries recorded it)."
               if any("@" in m for m in method_labels(runs).values()) else "")
    out_md.write_text(preamble +
        "Normalised score of the final policy, mean ± std over seeds (number of seeds), every method under the "
        "name its runs were made with" + (f", except: {columns_text(runs, columns)}" if columns else ".")
        + aliases + configs + "\n\n" + md + "\n\n"
        "Per method, mean ± std over seeds: the score it starts from (BC for the BC-initialised methods), "
        "final and best evaluated scores, the S-MDP return of the final θ, α, and the wall time of each stage.\n\n"
        + details_table(runs) + "\n\n"
        "The MGDA weight α over the iterations, per run: its range and interquartile range (adaptive: IQR ≥ "
        "0.05, the α study's rule).\n\n" + alpha_table(runs) + "\n\n"
        "The model-only safeguard `uncertainty_stop` (declared in the preamble, never used to choose): the real "
        "score of the θ it deploys, next to the final θ's, per run and per task × method.\n\n"
        + safeguard_table(runs) + "\n\n"
        "Learning curves: real-environment score against training progress, mean ± std over seeds "
        "(BC as its level); then the paper's Figure 2 per task: E (real score), M (model score of θ) and "
        "A = 1 − |M − E| / |E| on the returns, at each evaluation.\n\n" + images + "\n")
    if args.paper_tables:
        paper = load_paper_numbers(args.paper_numbers) if args.paper_numbers.is_file() else {}
        out_md.write_text(out_md.read_text() + "\n## The paper's tables\n\n"
                          + paper_tables(runs, paper, args.paper_numbers.name, reports, columns) + "\n")
    with open(out_csv, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    print(md)
    print(f"{len(runs)} runs -> {out_md}, {out_csv}, {len(curves)} plots")


if __name__ == "__main__":
    try:
        main()
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"error: {err}")
