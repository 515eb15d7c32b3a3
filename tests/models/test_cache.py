"""The S-MDP cache: a second fit with the same dataset, seed and config loads instead of training."""
import pytest
import torch

import torchrl_bies.models.cache as cache
from torchrl_bies.data import load_offline_data
from torchrl_bies.data.root import STORE_ENV_VAR
from torchrl_bies.models import EnsembleConfig, TrainConfig, fit_or_load_ensemble, load_ensemble

TINY = EnsembleConfig(num_members=3, num_elites=2, hidden=(16,), weight_decay=(0.0, 0.0))


def test_cache_hit_skips_training(root, monkeypatch):
    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    model, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=2), TINY, root=root, progress=False)
    assert not info["cache_hit"] and info["epochs"] == 2

    def must_not_train(*args, **kwargs):
        raise AssertionError("trained although a cached model exists")

    monkeypatch.setattr(cache, "fit_ensemble", must_not_train)
    again, info2 = fit_or_load_ensemble(data, TrainConfig(max_epochs=2), TINY, root=root, progress=False)
    assert info2["cache_hit"] and info2["path"] == info["path"]
    for (k, v), (k2, v2) in zip(model.state_dict().items(), again.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    with pytest.raises(AssertionError, match="trained although"):  # another seed is another model
        fit_or_load_ensemble(data, TrainConfig(max_epochs=2, seed=1), TINY, root=root, progress=False)


def test_saved_file_is_weights_only_and_corrupt_is_reported(root, tmp_path):
    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), TINY, root=root, progress=False)
    blob = torch.load(info["path"], weights_only=True)
    assert {"state_dict", "config", "info", "obs_dim", "act_dim"} <= set(blob)
    model, meta = load_ensemble(info["path"])
    assert model.elites.tolist() == meta["elites"]
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="corrupt saved ensemble"):
        load_ensemble(bad)


def test_gradient_step_budget_becomes_whole_epochs_and_a_loose_cap_keeps_the_cache_key(root):
    """The S-MDP budget does not grow with the dataset (issue #9): a step cap turns into whole epochs;
    a cap that does not bind is the same config, so models trained before the cap existed stay cached."""
    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    n_train = TrainConfig().split(len(data))[0]
    batches = -(-n_train // 256)
    plain = cache.ensemble_cache_path(data, TINY, TrainConfig(max_epochs=40), root)
    loose = cache.ensemble_cache_path(data, TINY, TrainConfig(max_epochs=40, max_gradient_steps=40 * batches), root)
    tight = cache.ensemble_cache_path(data, TINY, TrainConfig(max_epochs=40, max_gradient_steps=3 * batches), root)
    same_as_tight = cache.ensemble_cache_path(data, TINY, TrainConfig(max_epochs=3), root)
    assert plain == loose and tight == same_as_tight and tight != plain
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=40, max_gradient_steps=3 * batches - 1), TINY,
                                   root=root, progress=False)
    assert info["epochs"] == 2 and info["stopped_by"] == "max_epochs"


def test_training_options_at_their_original_value_keep_the_cache_key(root):
    """Options added after S-MDPs were shipped (a constant learning rate, PyTorch's default Adam) leave the
    key of every earlier training unchanged; any other value is a different S-MDP."""
    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    old = cache.ensemble_cache_key(data, TINY, TrainConfig(max_epochs=40))
    assert "lr_schedule" not in old and "fused_adam" not in old and "lr_min" not in old
    explicit = TrainConfig(max_epochs=40, lr_schedule="constant", lr_min=0.0, fused_adam=False)
    assert cache.ensemble_cache_path(data, TINY, explicit, root) == cache.ensemble_cache_path(
        data, TINY, TrainConfig(max_epochs=40), root)
    paths = {cache.ensemble_cache_path(data, TINY, TrainConfig(max_epochs=40, **kw), root)
             for kw in ({}, {"fused_adam": True}, {"lr_schedule": "cosine"}, {"lr_schedule": "cosine", "lr_min": 1e-5})}
    assert len(paths) == 4


def test_a_model_store_serves_a_trained_ensemble_without_training(root, tmp_path, monkeypatch):
    """A shipped S-MDP (``$TORCHRL_BIES_MODEL_STORE``, laid out like the cache) is loaded, not retrained."""
    import shutil
    from pathlib import Path

    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    _, info = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), TINY, root=root, progress=False)
    cached = Path(info["path"])
    store = tmp_path / "store"
    shutil.copytree(cached.parent, store / cached.parent.name)
    shutil.rmtree(cached.parent)
    monkeypatch.setenv(STORE_ENV_VAR, f"{tmp_path / 'missing'}:{store}")
    monkeypatch.setattr(cache, "fit_ensemble", lambda *a, **k: pytest.fail("trained although the store has it"))
    _, again = fit_or_load_ensemble(data, TrainConfig(max_epochs=1), TINY, root=root, progress=False)
    assert again["cache_hit"] and again["path"].startswith(str(store))


def test_snapshots_cache_the_shorter_budgets_ensembles_under_their_own_keys(root, tmp_path, monkeypatch, caplog):
    """``snapshots`` saves, while the S-MDP trains, the ensembles of shorter gradient-step budgets; a later
    run at such a budget loads one instead of training, and gets what training at that budget gives."""
    import shutil

    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    batches = -(-TrainConfig().split(len(data))[0] // 256)
    full = TrainConfig(max_gradient_steps=4 * batches, patience=99)
    short = TrainConfig(max_gradient_steps=2 * batches, patience=99)
    _, info = fit_or_load_ensemble(data, full, TINY, root=root, progress=False, snapshots=[2 * batches])
    short_path = cache.ensemble_cache_path(data, TINY, short, root)
    assert info["epochs"] == 4 and info["snapshots"] == [short_path.parent.name] and short_path.is_file()
    other = tmp_path / "other"  # the same dataset trained at the short budget from scratch, elsewhere
    shutil.copytree(root / "minari", other / "minari")
    fresh, fresh_info = fit_or_load_ensemble(load_offline_data("hopper", "random", num_steps=1500, root=other,
                                                               progress=False), short, TINY, root=other, progress=False)
    monkeypatch.setattr(cache, "fit_ensemble", lambda *a, **k: pytest.fail("trained although a snapshot exists"))
    snap, snap_info = fit_or_load_ensemble(data, short, TINY, root=root, progress=False)
    assert snap_info["cache_hit"] and snap_info["snapshot_of"] == cache.ensemble_cache_path(
        data, TINY, full, root).parent.name
    assert snap_info["epochs"] == fresh_info["epochs"] == 2 and snap_info["holdout_mse"] == fresh_info["holdout_mse"]
    for (k, v), (_, w) in zip(fresh.state_dict().items(), snap.state_dict().items()):
        assert torch.equal(v, w), k
    with caplog.at_level("WARNING", logger="torchrl_bies.models.cache"):  # trained already: no snapshot to take
        fit_or_load_ensemble(data, full, TINY, root=root, progress=False, snapshots=[3 * batches])
    assert f"no snapshot for budgets [{3 * batches}]" in caplog.text
    assert cache.snapshot_budgets(data, full, [4 * batches, 5 * batches]) == {}  # the training itself
    with pytest.raises(ValueError, match="constant learning rate"):
        fit_or_load_ensemble(data, TrainConfig(max_gradient_steps=4 * batches, lr_schedule="cosine"), TINY,
                             root=root, progress=False, snapshots=[batches])
