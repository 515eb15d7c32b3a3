"""The behaviour snapshots shipped in the package: every level of every shipped env generates and loads,
with returns ordered random < medium < expert."""
import pytest

from torchrl_bies.behavior.snapshots import package_snapshot_dir, read_package_index
from torchrl_bies.data import LEVELS, load_offline_data

SHIPPED = [env for env in ("hopper", "halfcheetah", "walker2d") if (package_snapshot_dir(env) / "index.json").is_file()]


def test_hopper_is_shipped():
    assert "hopper" in SHIPPED
    index, folder = read_package_index("hopper")
    assert (folder / index["medium"]["file"]).is_file() and (folder / index["expert"]["file"]).is_file()
    assert all((folder / s["policy"]).is_file() for s in index["replay_segments"] if s["policy"] != "random")


@pytest.mark.parametrize("env", SHIPPED)
def test_levels_load_and_returns_are_ordered(env, root):
    means = {}
    for level in LEVELS:
        data = load_offline_data(env, level, num_steps=4000, root=root, progress=False)
        assert len(data) > 0 and data.stats.num_episodes > 0
        means[level] = float(data.stats.episode_returns.mean())
    assert means["random"] < means["medium"] < means["expert"], means
