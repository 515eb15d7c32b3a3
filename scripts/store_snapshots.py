"""Stores in a model store the snapshots (``model.snapshots``) of the S-MDPs it holds, from the cache.

    python scripts/store_snapshots.py                          # artifacts/smdp from ~/.cache/torchrl_bies/models
    python scripts/store_snapshots.py --store DIR --cache DIR

``examples/sweep.py --smdp-store`` stores the snapshots a training's report names; a training resumed past a
snapshot's budget took that snapshot in an earlier process, so its report does not name it. This finds every
cached ensemble whose ``snapshot_of`` is a model in the store and copies it there, with its digest in the
store's manifest (``MANIFEST.sha256``). Ensembles are read with the project's loader (no pickle).
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from torchrl_bies.checkpoint import atomic_copy  # noqa: E402
from torchrl_bies.data.root import data_root  # noqa: E402
from torchrl_bies.digests import add_to_manifest  # noqa: E402
from torchrl_bies.models.cache import load_ensemble  # noqa: E402


def store_snapshots(store: Path, cache: Path) -> list[Path]:
    """Copies into ``store`` each ensemble under ``cache`` that is a snapshot of a model ``store`` holds;
    returns the stored files."""
    held = {d.name for d in store.iterdir() if (d / "ensemble.pt").is_file()}
    stored = []
    for folder in sorted(p for p in cache.iterdir() if p.is_dir() and p.name not in held):
        if not (folder / "ensemble.pt").is_file():
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an old file without a digest: still only read for its info
            _, info = load_ensemble(folder / "ensemble.pt")
        if info.get("snapshot_of") in held:
            target = atomic_copy(folder / "ensemble.pt", store / folder.name / "ensemble.pt")
            add_to_manifest(store, target)
            stored.append(target)
    return stored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--store", type=Path, default=REPO / "artifacts" / "smdp")
    parser.add_argument("--cache", type=Path, default=None, help="default: the data root's models/ folder")
    args = parser.parse_args()
    for path in store_snapshots(args.store, args.cache or data_root() / "models"):
        print(f"stored {path}")


if __name__ == "__main__":
    main()
