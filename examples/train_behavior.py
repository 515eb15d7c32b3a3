"""Trains a behaviour policy (TorchRL SAC) for the D4RL-protocol datasets, resumably.

    python examples/train_behavior.py --env hopper                  # ~1M frames, resumes if killed
    python examples/train_behavior.py --env walker2d --total-frames 1000000
    python examples/train_behavior.py --env hopper --export         # copy snapshots into the package

Run it in the background with one thread per process (``nohup ... &``); it
checkpoints every ``--checkpoint-every`` frames under
``$TORCHRL_BIES_DATA/behavior/<env>/seed<k>`` and resumes from there.
``--export`` copies the snapshots the dataset levels need (all up to medium,
plus the final one) into ``torchrl_bies/behavior/snapshots/<env>/`` so that
datasets regenerate on a fresh machine without training.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging

from torchrl_bies.behavior.sac import SACConfig, train_sac
from torchrl_bies.behavior.snapshots import export_snapshots
from torchrl_bies.data.root import data_root
from torchrl_bies.runtime import flush_denormals


def main() -> None:
    flush_denormals()  # long-trained networks hold denormal floats, slow on CPU
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for field in dataclasses.fields(SACConfig):
        if field.name == "hidden":
            continue
        parser.add_argument("--" + field.name.replace("_", "-"), type=type(field.default), default=field.default)
    parser.add_argument("--run-dir", default=None, help="default: <data root>/behavior/<env>/seed<seed>")
    parser.add_argument("--export", action="store_true", help="only export the run's snapshots into the package")
    parser.add_argument("--expert-rule", default="best_recent", choices=["best_recent", "final"],
                        help="expert = best of the last 5 snapshots on 20 episodes (default) or the last one")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO)
    cfg = SACConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(SACConfig) if f.name != "hidden"})
    run_dir = args.run_dir or data_root() / "behavior" / cfg.env / f"seed{cfg.seed}"
    if not args.export:
        train_sac(cfg, run_dir)
    print(export_snapshots(run_dir, cfg.env, expert_rule=args.expert_rule) if args.export else f"done: {run_dir}")


if __name__ == "__main__":
    main()
