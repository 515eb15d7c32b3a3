"""Behaviour snapshots: level selection, export, corrupt files, and generation from snapshots."""
import json

import numpy as np
import pytest
import torch

from torchrl_bies.policies.actor import ActorSpec, load_snapshot, make_actor, save_snapshot
from torchrl_bies.behavior.snapshots import export_snapshots, read_package_index, select_levels
from torchrl_bies.data import load_offline_data
from torchrl_bies.data.card import cut_episodes
from torchrl_bies.data.generate import generate_dataset
from torchrl_bies.data.minari_io import read_minari_dataset


def _snaps(returns, every=100):
    return [{"step": i * every, "file": f"s{i}.pt", "return_mean": r, "return_std": 0.0,
             "deterministic_return_mean": r, "frames": every} for i, r in enumerate(returns)]


def test_select_levels_medium_is_first_at_one_third():
    sel = select_levels(_snaps([5, 100, 290, 320, 900, 700, 960]), init_random_frames=150)
    assert sel["expert"]["file"] == "s6.pt"
    assert sel["medium"]["file"] == "s3.pt"  # first >= 960 / 3 = 320
    assert sel["replay_segments"] == [
        {"policy": "random", "frames": 100}, {"policy": "random", "frames": 50},
        {"policy": "s1.pt", "frames": 50}, {"policy": "s2.pt", "frames": 100}]
    assert sum(s["frames"] for s in sel["replay_segments"]) == sel["medium"]["step"]


def test_snapshot_roundtrip_and_corrupt(tmp_path):
    spec = ActorSpec(obs_dim=11, act_dim=3, low=[-1.0] * 3, high=[1.0] * 3, hidden=(32, 32))
    actor = make_actor(spec)
    from tensordict import TensorDict
    actor(TensorDict(observation=torch.zeros(1, 11), batch_size=[1]))
    save_snapshot(actor, spec, tmp_path / "a.pt")
    loaded, spec2 = load_snapshot(tmp_path / "a.pt")
    assert spec2 == spec
    for (k, v), (k2, v2) in zip(actor.state_dict().items(), loaded.state_dict().items()):
        assert k == k2 and torch.equal(v, v2)
    (tmp_path / "bad.pt").write_bytes(b"junk")
    with pytest.raises(ValueError, match="corrupt behaviour snapshot"):
        load_snapshot(tmp_path / "bad.pt")
    with pytest.raises(FileNotFoundError, match="behaviour snapshot not found"):
        load_snapshot(tmp_path / "missing.pt")


@pytest.fixture
def fake_run(tmp_path):
    """A behaviour run of three random-weight hopper actors, exported like a real one."""
    run = tmp_path / "run"
    spec = ActorSpec(obs_dim=11, act_dim=3, low=[-1.0] * 3, high=[1.0] * 3, hidden=(16,))
    torch.manual_seed(0)
    for i in range(3):
        a = make_actor(spec)
        save_snapshot(a, spec, run / "snapshots" / f"step_{i * 200:07d}.pt")
    index = {"env": "hopper", "gym_id": "Hopper-v5", "config": {}, "init_random_frames": 100,
             "snapshots": [{"step": i * 200, "file": f"step_{i * 200:07d}.pt", "return_mean": r,
                            "return_std": 1.0, "deterministic_return_mean": r, "frames": 200}
                           for i, r in enumerate([10.0, 50.0, 90.0])]}
    (run / "snapshots" / "index.json").write_text(json.dumps(index))
    dest = tmp_path / "package_snapshots"
    export_snapshots(run, "hopper", dest, expert_rule="final")
    return dest


def test_export_keeps_only_needed_snapshots(fake_run):
    index, folder = read_package_index("hopper", fake_run)
    assert index["medium"]["file"] == "step_0000200.pt" and index["expert"]["file"] == "step_0000400.pt"
    assert sorted(p.name for p in folder.glob("*.pt")) == ["step_0000000.pt", "step_0000200.pt",
                                                           "step_0000400.pt"]
    assert index["replay_segments"] == [{"policy": "random", "frames": 100},
                                        {"policy": "step_0000000.pt", "frames": 100}]


def test_missing_package_snapshots_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="train them with"):
        read_package_index("hopper", tmp_path / "none")


@pytest.mark.parametrize("level", ["random", "medium", "expert", "medium-replay", "medium-expert", "mixed"])
def test_levels_generate_from_snapshots(level, fake_run, root):
    data = load_offline_data("hopper", level, num_steps=400, root=root, snapshot_dir=fake_run, progress=False)
    expected = {"random": 400, "medium": 400, "expert": 400, "medium-replay": 200, "medium-expert": 800,
                "mixed": 1200}[level]
    assert expected <= len(data) < expected + 6 * 1000  # whole episodes: a part runs over by < 1 episode per shard
    # every episode ends where the env ends it: terminated, or truncated at its 1000th step
    ep, done = data.data["episode"], data.data["next", "done"].squeeze(-1)
    trunc = data.data["next", "truncated"].squeeze(-1)
    last = torch.cat([ep[1:] != ep[:-1], torch.tensor([True])])
    assert torch.equal(done, last)
    starts = torch.cat([torch.tensor([0]), torch.nonzero(ep[1:] != ep[:-1]).squeeze(-1) + 1])
    step = torch.arange(len(ep)) - starts[torch.searchsorted(starts, torch.arange(len(ep)), right=True) - 1]
    assert (step[trunc] == 999).all()
    assert cut_episodes(data.data) == 0  # the card's count agrees
    assert torch.isfinite(data.data["observation"]).all()


def test_policy_generation_deterministic(fake_run, tmp_path):
    kw = dict(num_steps=300, snapshot_dir=fake_run, progress=False)
    a = read_minari_dataset(generate_dataset("hopper", "medium", root=tmp_path / "a", **kw))
    b = read_minari_dataset(generate_dataset("hopper", "medium", root=tmp_path / "b", **kw))
    c = read_minari_dataset(generate_dataset("hopper", "medium", seed=2, root=tmp_path / "c", **kw))
    assert (a == b).all()
    assert not np.array_equal(a["action"].numpy(), c["action"].numpy())


def test_best_recent_expert_rule(tmp_path):
    from torchrl_bies.behavior.snapshots import choose_expert

    snaps = _snaps([5, 100, 290, 900, 700, 300])
    fake = {"s3.pt": 880.0, "s4.pt": 990.0, "s5.pt": 310.0, "s2.pt": 280.0, "s1.pt": 95.0}
    evaluate = lambda env, path, episodes: {"return_mean": fake[path.name], "return_std": 1.0,  # noqa: E731
                                            "episodes": episodes}
    best = choose_expert(tmp_path, "hopper", snaps, "best_recent", recent=3, episodes=20, evaluate=evaluate)
    assert best["file"] == "s4.pt" and best["return_mean"] == 990.0
    assert [c["step"] for c in best["candidates"]] == [300, 400, 500]
    sel = select_levels(snaps, init_random_frames=0, expert=best)
    assert sel["medium"]["file"] == "s3.pt"  # first >= 990 / 3 = 330 in the learner's own evaluations
    assert choose_expert(tmp_path, "hopper", snaps, "final")["file"] == "s5.pt"
    with pytest.raises(ValueError, match="valid choices: final, best_recent"):
        choose_expert(tmp_path, "hopper", snaps, "luckiest")
