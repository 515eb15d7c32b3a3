"""Writes docs/datasets.md: the dataset card of every generated dataset (computed, not typed).

    python examples/dataset_card.py                       # every env with shipped snapshots, six levels
    python examples/dataset_card.py --env hopper --out docs/datasets.md
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
from pathlib import Path

from torchrl_bies.behavior.snapshots import package_snapshot_dir
from torchrl_bies.data import ENVS, LEVELS
from torchrl_bies.data.card import card_row, render_card
from torchrl_bies.data.generate import DEFAULT_STEPS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="all")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-steps", type=int, default=DEFAULT_STEPS)
    parser.add_argument("--root", default=None)
    parser.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "docs" / "datasets.md"))
    args = parser.parse_args()
    envs = [e for e in ENVS if (package_snapshot_dir(e) / "index.json").is_file()] if args.env == "all" \
        else [args.env]
    rows = [card_row(env, level, args.seed, args.num_steps, args.root) for env in envs for level in LEVELS]
    behaviour = []
    for env in envs:
        index = json.loads((package_snapshot_dir(env) / "index.json").read_text())
        behaviour.append(f"- **{env}** ({index['gym_id']}): SAC trained {index['trained_frames']:,} frames; "
                         f"medium = snapshot at {index['medium']['step']:,} frames (evaluation return "
                         f"{index['medium']['return_mean']:.0f}), expert = snapshot at "
                         f"{index['expert']['step']:,} frames (evaluation return {index['expert']['return_mean']:.0f}); "
                         f"medium-replay = {sum(s['frames'] for s in index['replay_segments']):,} frames "
                         f"replayed from {len(index['replay_segments'])} segments.")
    text = "\n".join([
        "# Generated datasets",
        "",
        "Produced by `python examples/dataset_card.py` (do not edit by hand). D4RL protocol on Gymnasium "
        "MuJoCo v5, behaviour policies from the project's TorchRL SAC runs "
        "(`torchrl_bies/behavior/snapshots/`), policies sampled stochastically, "
        f"{args.num_steps:,} transitions per base level, generation seed {args.seed}. Normalised scores use "
        "D4RL's reference returns (stored as the Minari datasets' `ref_min_score`/`ref_max_score`).",
        "",
        render_card(rows),
        "",
        "Behaviour learners:",
        "",
        *behaviour,
        "",
        f"_Generated {datetime.date.today().isoformat()} on {platform.machine()} "
        f"({platform.python_version()})._",
        "",
    ])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
