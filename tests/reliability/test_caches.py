"""Shared caches: one builder at a time, no debris from killed writers, a root that chdir cannot move."""
import os
import threading
import time

from torchrl_bies.checkpoint import file_lock, remove_stale_temporaries


def test_two_processes_needing_the_same_smdp_train_it_once(root, monkeypatch):
    import torchrl_bies.models.cache as cache
    from torchrl_bies.data import load_offline_data
    from torchrl_bies.models import EnsembleConfig, GaussianEnsemble, TrainConfig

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
        results.append(GaussianEnsemble.fit(data, TrainConfig(max_epochs=1), tiny, root=root, progress=False)[1])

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
    from torchrl_bies.data.collect import RandomBehavior, collect_episodes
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
