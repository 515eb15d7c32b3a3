"""Shared caches: one builder at a time, no debris from killed writers, a root that chdir cannot move."""
import os
import threading
import time

import torch

from torchrl_bies.checkpoint import file_lock, remove_stale_temporaries


def test_two_processes_needing_the_same_smdp_train_it_once(root, monkeypatch):
    import torchrl_bies.models.cache as cache
    from torchrl_bies.data import load_offline_data
    from torchrl_bies.models import EnsembleConfig, TrainConfig, fit_or_load_ensemble

    data = load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False)
    tiny = EnsembleConfig(num_members=2, num_elites=1, hidden=(8,), weight_decay=(0.0, 0.0))
    real_fit, calls = cache.fit_ensemble, []

    def slow_fit(*args, **kwargs):
        calls.append(1)
        time.sleep(1.0)  # long enough for the other caller to arrive while training runs
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(cache, "fit_ensemble", slow_fit)
    results = []

    def fit():
        results.append(fit_or_load_ensemble(data, TrainConfig(max_epochs=1), tiny, root=root, progress=False)[1])

    threads = [threading.Thread(target=fit) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1
    assert sorted(r["cache_hit"] for r in results) == [False, True]


def test_lock_serialises_builders(tmp_path):
    order = []

    def build(name):
        with file_lock(tmp_path / "thing"):
            order.append(f"{name}+")
            time.sleep(0.2)
            order.append(f"{name}-")

    threads = [threading.Thread(target=build, args=(n,)) for n in "ab"]
    for t in threads:
        t.start()
        time.sleep(0.05)
    for t in threads:
        t.join()
    assert order in (["a+", "a-", "b+", "b-"], ["b+", "b-", "a+", "a-"])


def test_temporaries_of_dead_writers_are_removed(tmp_path):
    dead = tmp_path / ".tmp-999999999-abc"
    alive = tmp_path / f".tmp-{os.getpid()}-def"
    old = tmp_path / ".tmp-0123abcd"  # the former name: no pid, judged by age
    for d in (dead, alive, old):
        d.mkdir()
    os.utime(old, (time.time() - 2 * 86_400,) * 2)
    assert remove_stale_temporaries(tmp_path) == 2
    assert alive.exists() and not dead.exists() and not old.exists()


def test_minari_writer_cleans_up_after_a_killed_generation(tmp_path):
    from torchrl_bies.behavior.collect import RandomBehavior, collect_episodes
    from torchrl_bies.data.minari_io import write_minari_dataset

    debris = tmp_path / ".tmp-999999999-left-by-a-kill"
    debris.mkdir(parents=True)
    episodes = collect_episodes("hopper", RandomBehavior(), num_steps=50, seed=0, num_envs=2, progress=False)
    write_minari_dataset("t/hopper/x-v0", episodes, tmp_path, "hopper", (0.0, 1.0))
    assert not debris.exists() and not list(tmp_path.glob(".tmp-*"))


def test_relative_or_empty_data_root(tmp_path, monkeypatch):
    from torchrl_bies.data.root import data_root

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("TORCHRL_BIES_DATA", "rel/root")
    assert data_root() == tmp_path / "rel" / "root" and data_root().is_absolute()
    monkeypatch.setenv("TORCHRL_BIES_DATA", "")
    assert data_root().is_absolute() and data_root().name == "torchrl_bies"  # empty: the default, not cwd
    assert data_root("") == data_root()


def _buffer_folder(root):
    folders = [f for f in (root / "buffers" / "generated").iterdir() if f.is_dir()]
    assert len(folders) == 1
    return folders[0]


def _load(root, **kw):
    from torchrl_bies.data import load_offline_data

    return load_offline_data("hopper", "random", num_steps=1500, root=root, progress=False, **kw)


def test_truncated_memmap_is_rebuilt_not_zero_filled(root, caplog):
    first = _load(root)
    reference = first.data[:]["observation"].clone()
    memmap = _buffer_folder(root) / "rows" / "observation.memmap"
    memmap.write_bytes(memmap.read_bytes()[: memmap.stat().st_size // 2])
    again = _load(root)
    assert "is damaged (its files are not the size they were written with): rebuilding" in caplog.text
    assert torch.equal(again.data[:]["observation"], reference)  # not zeros in the second half


def test_garbage_in_the_action_memmap_is_rebuilt(root, caplog):
    first = _load(root)
    reference = first.data[:]["action"].clone()
    memmap = _buffer_folder(root) / "rows" / "action.memmap"
    memmap.write_bytes(b"\xff" * memmap.stat().st_size)  # NaN bit patterns, same size
    again = _load(root)
    assert "action.memmap differs from the SHA-256 it was built with" in caplog.text  # before its NaN check
    assert torch.equal(again.data[:]["action"], reference)


def test_garbage_stats_file_is_rebuilt(root, caplog):
    first = _load(root)
    (_buffer_folder(root) / "stats.pt").write_bytes(b"not a torch file")
    again = _load(root)
    assert "rebuilding it from its source" in caplog.text
    assert torch.equal(again.stats.obs_mean, first.stats.obs_mean)


def test_garbled_generated_metadata_is_regenerated(root, caplog):
    from torchrl_bies.data.generate import generated_dataset_path

    first = _load(root)
    meta = generated_dataset_path("hopper", "random", 0, 1500, root) / "data" / "metadata.json"
    meta.write_text("{not json")
    again = _load(root)
    assert "is damaged" in caplog.text and "regenerating" in caplog.text
    assert torch.equal(again.data[:]["observation"], first.data[:]["observation"])


def test_actions_out_of_bounds_warn_clip_or_raise(tmp_path, caplog):
    import h5py
    import numpy as np
    import pytest

    from torchrl_bies.data import OfflineDataError, load_offline_data

    f = tmp_path / "wide.hdf5"
    rng = np.random.default_rng(0)
    with h5py.File(f, "w") as h:
        h["observations"] = rng.normal(size=(20, 11)).astype(np.float32)
        actions = rng.uniform(-1, 1, size=(20, 3)).astype(np.float32)
        actions[:5, 0] = 3.0  # 5 of 20 rows outside [-1, 1]
        h["actions"] = actions
        h["rewards"] = rng.normal(size=20).astype(np.float32)
        h["terminals"] = np.zeros(20, bool)
        h["timeouts"] = np.zeros(20, bool)

    def load(mode):
        return load_offline_data("hopper", "medium", source="d4rl", path=f, root=tmp_path / "root", progress=False,
                                 actions=mode)

    kept = load("warn")
    assert "5 of 19 rows (26.32 %) have actions outside hopper's bounds (kept" in caplog.text  # last row: no next
    assert float(kept.data[:]["action"].max()) == 3.0
    clipped = load("clip")
    assert float(clipped.data[:]["action"].max()) == 1.0
    assert float(load("warn").data[:]["action"].max()) == 3.0  # clipping never reaches the cache on disk
    with pytest.raises(OfflineDataError, match="pass actions_out_of_bounds=clip"):
        load("raise")
    with pytest.raises(ValueError, match="valid choices: warn, clip, raise"):
        load("ignore")
