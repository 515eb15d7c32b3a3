"""Generated datasets: exact round trip episodes -> Minari -> replay buffer, determinism, atomicity."""
import h5py
import minari
import numpy as np
import pytest
import torch
from tensordict import MemoryMappedTensor

from torchrl_bies.data import load_offline_data
from torchrl_bies.behavior.collect import EPISODE_SEED_STRIDE, RandomBehavior, collect_episodes
from torchrl_bies.data.generate import generate_dataset, generated_dataset_path
from torchrl_bies.data.minari_io import read_minari_dataset, write_minari_dataset

N = 3000


def _flat(episodes, key, sl=slice(None)):
    return np.concatenate([np.asarray(e[key])[sl] for e in episodes])


def _assert_whole(episodes):
    """Every episode ends as the env ends it: terminated, or truncated at the 1000-step limit only."""
    for e in episodes:
        assert e["observations"].shape[0] == len(e["actions"]) + 1
        ends = e["terminations"] | e["truncations"]
        assert ends[-1] and not ends[:-1].any()  # exactly one end flag, at the last step
        assert e["terminations"][-1] or len(e["actions"]) == 1000
        assert not e["truncations"].any() or (len(e["actions"]) == 1000 and e["truncations"].nonzero()[0] == [999])


def test_collect_whole_episodes_shortest_prefix():
    eps = collect_episodes("hopper", RandomBehavior(), 777, seed=3, num_envs=8, progress=False)
    lengths = [len(e["actions"]) for e in eps]
    assert sum(lengths) >= 777 > sum(lengths[:-1])  # the shortest prefix holding 777: it runs over
    _assert_whole(eps)
    assert [e["seed"] for e in eps] == [3 * EPISODE_SEED_STRIDE + k for k in range(len(eps))]


def test_collect_runs_to_the_time_limit():
    """halfcheetah never terminates: a budget of 1,500 steps is two whole 1000-step episodes, never 1,500."""
    eps = collect_episodes("halfcheetah", RandomBehavior(), 1500, seed=0, num_envs=4, progress=False)
    assert [len(e["actions"]) for e in eps] == [1000, 1000]
    _assert_whole(eps)
    assert all(e["truncations"][-1] and not e["terminations"].any() for e in eps)


def test_collected_episodes_do_not_depend_on_simulators():
    a = collect_episodes("hopper", RandomBehavior(), 900, seed=4, num_envs=1, progress=False)
    b = collect_episodes("hopper", RandomBehavior(), 900, seed=4, num_envs=16, progress=False)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x["observations"], y["observations"])
        np.testing.assert_array_equal(x["actions"], y["actions"])


def test_roundtrip_episodes_minari_tensordict_exact(root):
    eps = collect_episodes("hopper", RandomBehavior(), N, seed=1, num_envs=8, progress=False)
    path = write_minari_dataset("test/hopper/rt-v0", eps, root, "hopper", (-20.0, 3000.0))
    td = read_minari_dataset(path)
    assert td.shape[0] == sum(len(e["actions"]) for e in eps) >= N
    np.testing.assert_array_equal(td["observation"].numpy(), _flat(eps, "observations", slice(None, -1)))
    np.testing.assert_array_equal(td["next", "observation"].numpy(), _flat(eps, "observations", slice(1, None)))
    np.testing.assert_array_equal(td["action"].numpy(), _flat(eps, "actions"))
    np.testing.assert_array_equal(td["next", "reward"].squeeze(-1).numpy(), _flat(eps, "rewards"))
    np.testing.assert_array_equal(td["next", "terminated"].squeeze(-1).numpy(), _flat(eps, "terminations"))
    np.testing.assert_array_equal(td["next", "truncated"].squeeze(-1).numpy(), _flat(eps, "truncations"))
    assert td["observation"].dtype == torch.float32 and td["action"].dtype == torch.float32


def test_load_generated_matches_minari_source_values(root):
    data = load_offline_data("hopper", "random", num_steps=N, root=root, progress=False)
    path = generated_dataset_path("hopper", "random", num_steps=N, root=root)
    ds = minari.MinariDataset(path / "data")
    obs = np.concatenate([e.observations[:-1] for e in ds.iterate_episodes()])
    rew = np.concatenate([e.rewards for e in ds.iterate_episodes()])
    act = np.concatenate([e.actions for e in ds.iterate_episodes()])
    stored = data.data
    assert N <= len(data) == ds.total_steps < N + 1000
    np.testing.assert_array_equal(stored["observation"].numpy(), obs.astype(np.float32))
    np.testing.assert_array_equal(stored["next", "reward"].squeeze(-1).numpy(), rew.astype(np.float32))
    np.testing.assert_array_equal(stored["action"].numpy(), act.astype(np.float32))
    # not all zeros (the TorchRL MinariExperienceReplay trap)
    assert stored["observation"].abs().sum() > 0 and stored["next", "reward"].abs().sum() > 0
    # the buffer is memory-mapped and samples TorchRL's keys
    assert all(isinstance(v, MemoryMappedTensor) for v in stored.values(True, True))
    batch = data.buffer.sample(32)
    for key in ["observation", "action", ("next", "observation"), ("next", "reward"),
                ("next", "terminated"), ("next", "truncated"), ("next", "done"), "episode"]:
        assert key in batch.keys(True)
    # statistics
    s = data.stats
    assert s.num_episodes == ds.total_episodes == s.init_states.shape[0]
    np.testing.assert_array_equal(s.init_states.numpy(),
                                  np.stack([e.observations[0] for e in ds.iterate_episodes()]).astype(np.float32))
    np.testing.assert_allclose(s.obs_mean.numpy(), obs.mean(0), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(s.obs_var.numpy(), obs.var(0, ddof=1), rtol=1e-3, atol=1e-6)
    assert s.ref_source == "minari metadata" and s.ref_scores == (-20.272305, 3234.3)
    # random hopper scores about 1 on D4RL's scale
    assert -5 < float(s.normalized_score(s.episode_returns.mean())) < 5


def test_generation_deterministic(tmp_path):
    a = read_minari_dataset(generate_dataset("hopper", "random", num_steps=1500, root=tmp_path / "a", progress=False))
    b = read_minari_dataset(generate_dataset("hopper", "random", num_steps=1500, root=tmp_path / "b", progress=False))
    c = read_minari_dataset(generate_dataset("hopper", "random", seed=1, num_steps=1500, root=tmp_path / "c",
                                             progress=False))
    assert (a == b).all()
    assert not torch.equal(a["observation"], c["observation"])


def test_cache_reused_and_invalidated(root):
    first = load_offline_data("hopper", "random", num_steps=1000, root=root, progress=False)
    folder = next(p for p in (root / "buffers" / "generated").iterdir() if p.is_dir())
    stamp = (folder / "fingerprint.txt").stat().st_mtime_ns
    load_offline_data("hopper", "random", num_steps=1000, root=root, progress=False)
    assert (folder / "fingerprint.txt").stat().st_mtime_ns == stamp  # hit: not rebuilt
    # a byte-identical regeneration (new files, new mtimes) keeps the cache and the fingerprint that
    # keys the S-MDP cache
    source = generate_dataset("hopper", "random", num_steps=1000, root=root, overwrite=True, progress=False)
    again = load_offline_data("hopper", "random", num_steps=1000, root=root, progress=False)
    assert (folder / "fingerprint.txt").stat().st_mtime_ns == stamp
    assert again.fingerprint == first.fingerprint
    # other content under the same name: rebuilt, with another fingerprint
    with h5py.File(source / "data" / "main_data.hdf5", "r+") as f:  # keeps its id and its episodes' lengths
        f["episode_0"]["observations"][...] = f["episode_0"]["observations"][()] + 1.0
    changed = load_offline_data("hopper", "random", num_steps=1000, root=root, progress=False)
    assert (folder / "fingerprint.txt").stat().st_mtime_ns != stamp
    assert changed.fingerprint != first.fingerprint
    assert not torch.equal(changed.data["observation"][:100], first.data["observation"][:100])


def test_killed_generation_leaves_no_dataset(root, monkeypatch):
    def dies(*args, **kwargs):
        raise KeyboardInterrupt("killed while writing")

    monkeypatch.setattr(minari, "create_dataset_from_buffers", dies)
    with pytest.raises(KeyboardInterrupt):
        generate_dataset("hopper", "random", num_steps=500, root=root, progress=False)
    monkeypatch.undo()
    assert not generated_dataset_path("hopper", "random", num_steps=500, root=root).exists()
    leftovers = list((root / "minari").glob(".tmp*")) if (root / "minari").exists() else []
    assert not leftovers
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_offline_data("hopper", "random", num_steps=500, root=root, generate=False)


def test_sharded_collection_independent_of_workers():
    from torchrl_bies.behavior.collect import collect_sharded

    a = collect_sharded("hopper", RandomBehavior(), 20_002, seed=5, num_envs=8, shards=2, workers=1, progress=False)
    b = collect_sharded("hopper", RandomBehavior(), 20_002, seed=5, num_envs=8, shards=2, workers=2, progress=False)
    assert 20_002 <= sum(len(e["actions"]) for e in a) < 20_002 + 2 * 1000  # whole episodes, per shard
    _assert_whole(a)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x["observations"], y["observations"])
        np.testing.assert_array_equal(x["actions"], y["actions"])
