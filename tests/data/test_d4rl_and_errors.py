"""D4RL-layout HDF5 files (time-outs, terminals, next_observations) and every bad input."""
import h5py
import numpy as np
import pytest
import torch

from torchrl_bies.data import OfflineDataError, load_offline_data, read_d4rl_hdf5
from torchrl_bies.data.generate import generated_dataset_path


def _write(path, n=10, obs_dim=11, act_dim=3, next_obs=False, drop=(), lengths=None, **override):
    rng = np.random.default_rng(0)
    arrays = {
        "observations": rng.normal(size=(n, obs_dim)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.zeros(n, bool),
    }
    # episodes: rows 0-3 end by time-out, 4-6 by termination, 7-9 run to the end of the file
    if n == 10:
        arrays["timeouts"][3] = True
        arrays["terminals"][6] = True
    if next_obs:
        arrays["next_observations"] = rng.normal(size=(n, obs_dim)).astype(np.float32)
    arrays.update(override)
    with h5py.File(path, "w") as h:
        for k, v in arrays.items():
            if k not in drop:
                h[k] = v[: lengths[k]] if lengths and k in lengths else v
    return arrays


def test_d4rl_without_next_observations_drops_unreal_rows(tmp_path, root):
    f = tmp_path / "hopper-tiny.hdf5"
    a = _write(f)
    td = read_d4rl_hdf5(f)
    assert td["real_next"].tolist() == [True, True, True, False, True, True, False, True, True, False]
    assert td["episode"].tolist() == [0, 0, 0, 0, 1, 1, 1, 2, 2, 2]
    data = load_offline_data("hopper", "medium", source="d4rl", path=f, root=root, progress=False)
    assert len(data) == 7 and data.dropped["not_real_next"] == 3
    kept = [0, 1, 2, 4, 5, 7, 8]
    np.testing.assert_array_equal(data.data["observation"].numpy(), a["observations"][kept])
    np.testing.assert_array_equal(data.data["next", "observation"].numpy(), a["observations"][[k + 1 for k in kept]])
    np.testing.assert_array_equal(data.data["next", "reward"].squeeze(-1).numpy(), a["rewards"][kept])
    # rho_0: the first observation of each of the three episodes
    np.testing.assert_array_equal(data.stats.init_states.numpy(), a["observations"][[0, 4, 7]])
    assert data.stats.ref_source == "d4rl"
    np.testing.assert_allclose(data.stats.episode_returns.numpy(),
                               [a["rewards"][0:4].sum(), a["rewards"][4:7].sum(), a["rewards"][7:].sum()], rtol=1e-6)


def test_d4rl_with_next_observations_keeps_timeouts(tmp_path, root):
    f = tmp_path / "with_next.hdf5"
    a = _write(f, next_obs=True)
    data = load_offline_data("hopper", "medium", source="d4rl", path=f, root=root, progress=False)
    assert len(data) == 10 and data.dropped["not_real_next"] == 0
    np.testing.assert_array_equal(data.data["next", "observation"].numpy(), a["next_observations"])
    assert data.data["next", "truncated"].squeeze(-1).tolist()[3] and data.data["next", "terminated"].squeeze(-1)[6]
    assert data.data["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist() == [3, 6]


@pytest.mark.parametrize("kwargs, match", [
    ({"env": "ant"}, "unknown env 'ant'; valid choices: hopper, halfcheetah, walker2d"),
    ({"level": "super"}, "unknown level 'super'; valid choices: random, medium"),
    ({"source": "rlds"}, "unknown source 'rlds'; valid choices: generated, minari, d4rl"),
    ({"nonfinite": "ignore"}, "unknown nonfinite mode 'ignore'; valid choices: raise, drop"),
])
def test_unknown_names(kwargs, match, root):
    args = {"env": "hopper", "level": "medium", "root": root, **kwargs}
    with pytest.raises(ValueError, match=match):
        load_offline_data(args.pop("env"), args.pop("level"), **args)


def test_missing_file(tmp_path, root):
    with pytest.raises(FileNotFoundError, match="D4RL file not found"):
        load_offline_data("hopper", "medium", source="d4rl", path=tmp_path / "nope.hdf5", root=root)


def test_corrupt_file(tmp_path, root):
    f = tmp_path / "corrupt.hdf5"
    f.write_bytes(b"\x00not an hdf5 file" * 100)
    with pytest.raises(OfflineDataError, match="corrupt or non-HDF5 file"):
        load_offline_data("hopper", "medium", source="d4rl", path=f, root=root)


def test_missing_keys(tmp_path, root):
    f = tmp_path / "nokeys.hdf5"
    _write(f, drop=("timeouts", "rewards"))
    with pytest.raises(OfflineDataError, match=r"lacks required keys \['rewards', 'timeouts'\]"):
        load_offline_data("hopper", "medium", source="d4rl", path=f, root=root)


def test_mismatched_lengths(tmp_path, root):
    f = tmp_path / "short.hdf5"
    _write(f, lengths={"actions": 9})
    with pytest.raises(OfflineDataError, match="mismatched lengths.*'actions': 9"):
        load_offline_data("hopper", "medium", source="d4rl", path=f, root=root)


def test_nonfinite_rows_refused_then_dropped(tmp_path, root):
    f = tmp_path / "nan.hdf5"
    obs = np.random.default_rng(1).normal(size=(10, 11)).astype(np.float32)
    obs[1, 2] = np.nan
    rew = np.ones(10, np.float32)
    rew[5] = np.inf
    _write(f, next_obs=True, observations=obs, rewards=rew)
    with pytest.raises(OfflineDataError, match="2 of 10 rows contain NaN/inf; drop them with data.nonfinite=drop"):
        load_offline_data("hopper", "medium", source="d4rl", path=f, root=root)
    data = load_offline_data("hopper", "medium", source="d4rl", path=f, root=root, nonfinite="drop")
    assert len(data) == 8 and data.dropped["nonfinite"] == 2
    assert torch.isfinite(data.data["observation"]).all() and torch.isfinite(data.stats.obs_mean).all()


def test_empty_dataset(tmp_path, root):
    f = tmp_path / "empty.hdf5"
    _write(f, n=0)
    with pytest.raises(OfflineDataError, match="dataset is empty"):
        load_offline_data("hopper", "medium", source="d4rl", path=f, root=root)


def test_corrupt_generated_dataset(root):
    load_offline_data("hopper", "random", num_steps=300, root=root, progress=False)
    main = next((generated_dataset_path("hopper", "random", num_steps=300, root=root) / "data").glob("*.hdf5"))
    main.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="corrupt Minari dataset .*: restore it, or delete it"):
        load_offline_data("hopper", "random", num_steps=300, root=root, progress=False, generate=False)
    again = load_offline_data("hopper", "random", num_steps=300, root=root, progress=False)  # regenerated
    assert len(again) > 0


def test_minari_source_without_dataset_names_the_id(root, monkeypatch, tmp_path):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari_cache"))
    import minari

    def offline(*args, **kwargs):
        raise ConnectionError("no network")

    monkeypatch.setattr(minari, "load_dataset", offline)
    with pytest.raises(OfflineDataError, match="Minari dataset 'mujoco/hopper/medium-v0' is in neither local "
                                               "Minari root .* copy it under"):
        load_offline_data("hopper", "medium", source="minari", root=root)


def test_minari_source_reads_the_projects_local_minari_root_offline(root, monkeypatch):
    """A Minari dataset under ``<data root>/minari`` (e.g. ``scripts/linear_dataset.py``'s) loads without
    the minari package's own root or network."""
    import minari

    from torchrl_bies.behavior.collect import RandomBehavior, collect_episodes
    from torchrl_bies.data.minari_io import write_minari_dataset

    monkeypatch.setattr(minari, "load_dataset", lambda *a, **k: pytest.fail("asked minari's own root"))
    episodes = collect_episodes("hopper", RandomBehavior(), num_steps=300, seed=0, num_envs=4, progress=False)
    write_minari_dataset("mine/hopper/tiny-v0", episodes, root / "minari", "hopper", (0.0, 100.0))
    data = load_offline_data("hopper", "medium", source="minari", dataset_id="mine/hopper/tiny-v0", root=root,
                             progress=False)
    assert data.dataset_id == "mine/hopper/tiny-v0" and data.stats.ref_scores == (0.0, 100.0)
    # Minari keeps the last next-observation of every episode: every row is real
    assert len(data) == sum(len(e["actions"]) for e in episodes)


def test_d4rl_experience_replay_zeroed_rows_dropped(root):
    """``D4RLExperienceReplay`` reads TorchRL's memmap cache; its zeroed done rows must not survive."""
    from tensordict import TensorDict

    n = 12
    g = torch.Generator().manual_seed(0)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[[4, 9]] = True
    nxt = torch.randn(n, 11, generator=g)
    nxt[done.squeeze(-1)] = 0  # what TorchRL does to every done row
    td = TensorDict({
        "observation": torch.randn(n, 11, generator=g), "action": torch.randn(n, 3, generator=g),
        "next": {"observation": nxt, "reward": torch.randn(n, 1, generator=g),
                 "terminated": done.clone(), "truncated": torch.zeros(n, 1, dtype=torch.bool),
                 "done": done.clone()},
    }, batch_size=[n])
    td.memmap(root / "d4rl" / "hopper-medium-v2")
    data = load_offline_data("hopper", "medium", source="d4rl", root=root, progress=False)
    assert len(data) == n - 2 and data.dropped["not_real_next"] == 2
    assert (data.data["next", "observation"].abs().sum(-1) > 0).all()
    keep = ~done.squeeze(-1)
    np.testing.assert_array_equal(data.data["observation"].numpy(), td["observation"][keep].numpy())
    assert data.stats.num_episodes == 3
