"""scripts/store_snapshots.py: a stored model's snapshots go into the store, with their digests; others stay."""
import runpy
from pathlib import Path

import torch

from torchrl_bies.digests import manifest_problem, read_manifest
from torchrl_bies.models.cache import save_ensemble
from torchrl_bies.models.ensemble import GaussianEnsemble

REPO = Path(__file__).resolve().parents[2]


def _ensemble(path: Path, **info):
    torch.manual_seed(0)
    save_ensemble(path, GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=(4,), weight_decay=(0.0, 0.0)),
                  info)


def test_snapshots_of_stored_models_are_stored_and_others_are_not(tmp_path):
    store, cache = tmp_path / "store", tmp_path / "cache"
    _ensemble(store / "env-v1-seed0-aaaa" / "ensemble.pt")
    _ensemble(cache / "env-v1-seed0-aaaa" / "ensemble.pt")  # the stored model itself: already there
    _ensemble(cache / "env-v1-seed0-bbbb" / "ensemble.pt", snapshot_of="env-v1-seed0-aaaa", epochs=9)
    _ensemble(cache / "env-v1-seed0-cccc" / "ensemble.pt", snapshot_of="env-v1-seed1-dddd")  # not stored
    _ensemble(cache / "env-v1-seed0-eeee" / "ensemble.pt")  # no snapshot
    (cache / "env-v1-seed0-ffff").mkdir()  # a training in progress: no ensemble yet
    stored = runpy.run_path(str(REPO / "scripts" / "store_snapshots.py"))["store_snapshots"](store, cache)
    assert [p.parent.name for p in stored] == ["env-v1-seed0-bbbb"]
    assert sorted(p.name for p in store.iterdir() if p.is_dir()) == ["env-v1-seed0-aaaa", "env-v1-seed0-bbbb"]
    assert list(read_manifest(store)) == ["env-v1-seed0-bbbb/ensemble.pt"]
    assert manifest_problem(store, stored[0]) is None
