"""Writes docs/datasets.md: the dataset card of every generated dataset (computed, not typed).

    python examples/dataset_card.py                       # every env with shipped snapshots, six levels
    python examples/dataset_card.py --env hopper --out docs/datasets.md
    python examples/dataset_card.py --levels medium-replay       # some levels only (the card says which)
    python examples/dataset_card.py --check --env hopper --levels medium   # on another CPU: the same bits?
    python examples/dataset_card.py --replay-scores     # after a medium-replay BC run is archived

``--replay-scores`` rewrites only the medium-replay section (behaviour and archived BC scores of both
editions) from the card's own table, without the data: run it when a BC run is archived.
``--check`` regenerates (or loads) the datasets chosen, compares their digests with the card's, records the
result in ``docs/datasets_checks.csv`` and rewrites only the card's "Checked on other machines" section; it
exits with 1 when a digest differs.

The medium-replay BC scores come from the archived ``bc`` runs: ``docs/results_runs`` (the first edition)
and ``docs/results_runs_v1`` (this one); a run archived later shows once the card is generated again.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
from pathlib import Path

from torchrl_bies.behavior.snapshots import package_snapshot_dir
from torchrl_bies.data import ENVS, LEVELS
from torchrl_bies.data.card import (CHECKS_HEADING, PROTOCOL_HEADING, REPLAY_HEADING, card_digests, card_row,
                                    card_rows, card_with_checks, check_digests, checks_section, edition_comparison,
                                    read_checks, record_checks, render_card, replace_section)
from torchrl_bies.data.generate import DATASET_VERSION, DEFAULT_STEPS
from torchrl_bies.runtime import machine_name

DOCS = Path(__file__).resolve().parents[1] / "docs"
def replay_section(rows, runs_v0, runs) -> str:
    """The card's section setting medium-replay's behaviour and BC scores next to the first edition's."""
    return "\n".join([
        REPLAY_HEADING, "",
        "Behaviour score: the dataset's mean normalised episode return. BC score: the final score of "
        "`python examples/bies.py env=<env> data=medium-replay algo=bc` (the behaviour clone in the real "
        "environment), mean ± std over seeds (seeds), from the archived runs (`docs/results_runs` for `-v0`, "
        f"`docs/results_runs_v{DATASET_VERSION}` for `-v{DATASET_VERSION}`); `–`: no such run archived yet. The "
        "first edition's episodes stopped at about 156 steps, so its behaviour scores are returns of at most about "
        "156 steps.",
        "", edition_comparison(rows, runs_v0, runs, 0, DATASET_VERSION)])


def check(args, envs: list[str], levels: list[str]) -> int:
    """--check: the local datasets' digests against the card's; the card's checks section rewritten."""
    card = Path(args.out).read_text()
    checks = check_digests(card_digests(card), [(e, lv) for e in envs for lv in levels], machine_name(),
                           args.seed, args.num_steps, args.root)
    for c in checks:
        print(f"{c.env}-{c.level}: {c.digest} " + ("= the card's" if c.match else f"!= the card's {c.card_digest}"))
    checks_csv = Path(args.checks)
    Path(args.out).write_text(card_with_checks(card, record_checks(checks_csv, checks), checks_csv.name))
    return 0 if all(c.match for c in checks) else 1

PROTOCOL = [
    PROTOCOL_HEADING,
    "",
    "- **D4RL v2** (MuJoCo v3 envs) trained SAC per env; `medium` is 1M steps of a policy stopped at about a "
    "third of the expert's return, `expert` 1M steps of the trained policy, `random` 1M steps of a randomly "
    "initialised policy, `medium-replay` the training run's replay buffer until medium (hopper / halfcheetah / "
    "walker2d: 402k / 202k / 302k transitions), `medium-expert` medium + expert (2M). Episodes end by "
    "termination or at the 1000-step time limit, marked as a timeout.",
    "- **Ours**: Gymnasium MuJoCo v5, the project's TorchRL SAC snapshots; `random` samples uniform actions "
    "(as Minari); `mixed` = random + medium + expert (3M, the paper's definition).",
    "- **Whole episodes, every level**: an episode ends only by termination or at step 1000 (`truncations` "
    "is set there and nowhere else). `random`, `medium` and `expert` collect, in 2 parts, the shortest run "
    "of whole episodes holding the part's half of the steps: a level holds a little more than 1,000,000 "
    "transitions (less than one episode more per part). The first edition (`-v0`) stopped at exactly 1M "
    "and cut each part's last episode per simulator (64 per level).",
    "- **medium-replay** is the learner's history replayed from its snapshots (saved every 10,000 frames): "
    "one simulator, episodes one after the other in the learner's order, each played to its end by the "
    "snapshot of the segment its first frame falls in (uniform actions in the 5,000-frame warm-up), until the "
    "recorded frames are reached; the last episode runs over them. D4RL's buffer holds the actions of a "
    "policy that improves as it trains, within episodes too; ours changes policy every 10,000 frames, "
    "between episodes only. Our "
    "learners reached medium sooner (see below), so our medium-replay is smaller than D4RL's. The first "
    "edition replayed each segment over 2 x 32 simulators and cut every episode at about 156 steps.",
    "- **The same bits on every CPU**: the behaviour's actions are computed with certified float32 "
    "rounding (`torchrl_bies/behavior/exact.py`) and each episode draws its noise from its own generator, "
    "so neither the CPU's instruction set, the thread count nor the worker count changes a dataset "
    "(`tests/data/test_same_bits.py`, which forces other torch, MKL, OpenBLAS and numpy kernels and thread "
    "counts). A dataset regenerated on another CPU model shows the digest above: `python "
    "examples/dataset_card.py --check` compares them and records the result below.",
    "- The first edition's card (`-v0`): [datasets_v0.md](datasets_v0.md).",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="all")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--levels", default="all", help="comma-separated levels (default: all six)")
    parser.add_argument("--num-steps", type=int, default=DEFAULT_STEPS)
    parser.add_argument("--root", default=None)
    parser.add_argument("--out", default=str(DOCS / "datasets.md"))
    parser.add_argument("--runs-v0", default=str(DOCS / "results_runs"), help="archived runs of the first edition")
    parser.add_argument("--runs", default=str(DOCS / f"results_runs_v{DATASET_VERSION}"),
                        help="archived runs of this edition")
    parser.add_argument("--check", action="store_true",
                        help="compare the chosen datasets' digests with the card's (--out) instead of writing it")
    parser.add_argument("--checks", default=str(DOCS / "datasets_checks.csv"), help="where the checks are recorded")
    parser.add_argument("--replay-scores", action="store_true",
                        help="rewrite only the card's medium-replay section (--out) from its table and the archives")
    args = parser.parse_args()
    envs = [e for e in ENVS if (package_snapshot_dir(e) / "index.json").is_file()] if args.env == "all" \
        else [args.env]
    levels = LEVELS if args.levels == "all" else [lv.strip() for lv in args.levels.split(",")]
    if args.check:
        sys.exit(check(args, envs, levels))
    if args.replay_scores:  # the archives gained runs: no data needed, the card's own table gives the rows
        card = Path(args.out).read_text()
        section = replay_section(card_rows(card), args.runs_v0, args.runs)
        Path(args.out).write_text(replace_section(card, REPLAY_HEADING, section, before=CHECKS_HEADING))
        print(section)
        return
    rows = [card_row(env, level, args.seed, args.num_steps, args.root) for env in envs for level in levels]
    behaviour = []
    for env in envs:
        index = json.loads((package_snapshot_dir(env) / "index.json").read_text())
        behaviour.append(f"- **{env}** ({index['gym_id']}): SAC trained {index['trained_frames']:,} frames; "
                         f"medium = snapshot at {index['medium']['step']:,} frames (evaluation return "
                         f"{index['medium']['return_mean']:.0f}), expert = snapshot at "
                         f"{index['expert']['step']:,} frames (evaluation return {index['expert']['return_mean']:.0f}); "
                         f"medium-replay = {sum(s['frames'] for s in index['replay_segments']):,} frames "
                         f"replayed from {len(index['replay_segments'])} segments.")
    cut = [f"{r.env}-{r.level} ({r.cut:,})" for r in rows if r.cut]
    whole = ("Episodes cut: none. On every level above, every episode ends by termination or at step 1000, where "
             "`truncations` is set and nowhere else (counted on the data by `torchrl_bies.data.card.cut_episodes`)."
             if not cut else f"Episodes cut (ending neither by termination nor at step 1000): {', '.join(cut)}.")
    replay = [] if "medium-replay" not in levels else ["", replay_section(rows, args.runs_v0, args.runs)]
    text = "\n".join([
        "# Generated datasets",
        "",
        "Produced by `python examples/dataset_card.py` (do not edit by hand). D4RL protocol on Gymnasium "
        "MuJoCo v5, behaviour policies from the project's TorchRL SAC runs "
        "(`torchrl_bies/behavior/snapshots/`), policies sampled stochastically, "
        f"at least {args.num_steps:,} transitions per base level in whole episodes, generation seed {args.seed}, "
        f"edition `-v{DATASET_VERSION}`. Normalised scores use D4RL's reference returns (stored as the Minari "
        "datasets' `ref_min_score`/`ref_max_score`).",
        "",
        render_card(rows),
        *([] if levels == LEVELS else ["", f"Levels on this card: {', '.join(levels)} only; the others are not "
                                           f"generated in this edition yet (`python examples/dataset_card.py`)."]),
        "",
        whole,
        *replay,
        "",
        checks_section(read_checks(args.checks), Path(args.checks).name),
        "",
        *PROTOCOL,
        "",
        "Behaviour learners:",
        "",
        *behaviour,
        "",
        f"_Generated {datetime.date.today().isoformat()} on {machine_name()} "
        f"(Python {platform.python_version()})._",
        "",
    ])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
