"""Generates D4RL-protocol datasets from the shipped behaviour snapshots (Minari format).

    python examples/generate_datasets.py --env hopper --level medium
    python examples/generate_datasets.py --env hopper --level all          # the six levels
    python examples/generate_datasets.py --env all --level all --seed 1
    python examples/generate_datasets.py --env walker2d --level expert --workers 1   # one process

Datasets go under ``$TORCHRL_BIES_DATA/minari`` (default ``~/.cache/torchrl_bies``);
an existing dataset is reused unless ``--overwrite``. Prints a summary line per
dataset with its generation time.
"""
from __future__ import annotations

import argparse
import time

from torchrl_bies.data import ENVS, LEVELS, load_offline_data
from torchrl_bies.data.generate import DEFAULT_STEPS, generate_dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="hopper", help=f"one of {', '.join(ENVS)} or 'all'")
    parser.add_argument("--level", default="medium", help=f"one of {', '.join(LEVELS)} or 'all'")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-steps", type=int, default=DEFAULT_STEPS, help="transitions per base level")
    parser.add_argument("--num-envs", type=int, default=32, help="simulators stepped side by side")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes collecting a level's parts (default: one per CPU, at most 2; "
                             "the data do not depend on it)")
    parser.add_argument("--root", default=None, help="data root (default $TORCHRL_BIES_DATA or ~/.cache/torchrl_bies)")
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args()
    for name in ("num_steps", "num_envs", "workers"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be a positive integer, got {getattr(args, name)}")
    envs = list(ENVS) if args.env == "all" else [args.env]
    levels = list(LEVELS) if args.level == "all" else [args.level]
    for env in envs:
        for level in levels:
            t0 = time.perf_counter()
            path = generate_dataset(env, level, args.seed, args.num_steps, args.root, args.num_envs,
                                    overwrite=args.overwrite, workers=args.workers)
            gen_s = time.perf_counter() - t0
            data = load_offline_data(env, level, seed=args.seed, num_steps=args.num_steps, root=args.root)
            s = data.stats
            score = s.normalized_score(s.episode_returns)
            print(f"{env}-{level}: {s.num_transitions} transitions, {s.num_episodes} episodes, "
                  f"return {s.episode_returns.mean():.1f} ± {s.episode_returns.std():.1f}, "
                  f"normalised {score.mean():.1f}, generated in {gen_s:.1f} s -> {path}")


if __name__ == "__main__":
    try:
        main()
    except (ValueError, FileNotFoundError) as err:  # bad input: one line, no traceback
        raise SystemExit(f"error: {err}")
