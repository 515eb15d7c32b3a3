"""Stores in a model store the snapshots (``model.snapshots``) of the S-MDPs it holds, from the cache.

    python scripts/store_snapshots.py                          # artifacts/smdp from ~/.cache/torchrl_bies/models
    python scripts/store_snapshots.py --store DIR --cache DIR

``examples/sweep.py --smdp-store`` stores a trained S-MDP's snapshots with it (also those a resumed training
took before its resume, which its report does not name); this does the same for every model already in a store
(:func:`torchrl_bies.models.cache.store_snapshots`), e.g. one stored by an older sweep.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from torchrl_bies.data.root import data_root  # noqa: E402
from torchrl_bies.models.cache import store_snapshots  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", type=Path, default=REPO / "artifacts" / "smdp")
    parser.add_argument("--cache", type=Path, default=None, help="default: the data root's models/ folder")
    args = parser.parse_args()
    for path in store_snapshots(args.store, args.cache or data_root() / "models"):
        print(f"stored {path}")


if __name__ == "__main__":
    main()
