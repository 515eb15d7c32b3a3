"""models.cache.store_snapshots (scripts/store_snapshots.py, examples/sweep.py --smdp-store): a stored model's
snapshots go into the store, with their digests; others stay."""
import runpy
from pathlib import Path

import torch

from torchrl_bies.digests import manifest_problem, read_manifest
from torchrl_bies.models.cache import save_ensemble, store_snapshots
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


def test_only_the_snapshots_of_the_model_asked_for(tmp_path):
    """The sweep stores, after each trained S-MDP, that model's snapshots only (``of``), also those taken before
    a resume, which its report does not name."""
    store, cache = tmp_path / "store", tmp_path / "cache"
    for model in ("m-seed0-aaaa", "m-seed1-dddd"):
        _ensemble(store / model / "ensemble.pt")
    _ensemble(cache / "m-seed0-bbbb" / "ensemble.pt", snapshot_of="m-seed0-aaaa", epochs=9)
    _ensemble(cache / "m-seed1-cccc" / "ensemble.pt", snapshot_of="m-seed1-dddd", epochs=9)
    assert [p.parent.name for p in store_snapshots(store, cache, of="m-seed1-dddd")] == ["m-seed1-cccc"]
    assert not (store / "m-seed0-bbbb").exists()
    assert store_snapshots(store, cache, of="m-seed1-dddd") == []  # already there: nothing twice
    assert store_snapshots(tmp_path / "no_store", cache) == [] and store_snapshots(store, tmp_path / "none") == []


def test_a_corrupt_file_in_the_cache_is_skipped_and_never_stored(tmp_path, caplog):
    store, cache = tmp_path / "store", tmp_path / "cache"
    _ensemble(store / "m-seed0-aaaa" / "ensemble.pt")
    _ensemble(cache / "m-seed0-bbbb" / "ensemble.pt", snapshot_of="m-seed0-aaaa", epochs=9)
    broken = cache / "m-seed0-0000" / "ensemble.pt"  # sorted first, so the others come after it
    _ensemble(broken, snapshot_of="m-seed0-aaaa", epochs=4)
    broken.write_bytes(broken.read_bytes()[:-64])
    assert [p.parent.name for p in store_snapshots(store, cache)] == ["m-seed0-bbbb"]
    assert not (store / "m-seed0-0000").exists()
    assert "not stored: corrupt saved ensemble" in caplog.text
