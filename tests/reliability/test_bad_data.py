"""A dataset that does not fit the env is refused when it loads, before any S-MDP is trained (issue #10)."""
import h5py
import numpy as np
import pytest

from torchrl_bies.data import load_offline_data


def _d4rl_file(path, obs_dim, act_dim, n=20):
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as h:
        h["observations"] = rng.normal(size=(n, obs_dim)).astype(np.float32)
        h["actions"] = rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32)
        h["rewards"] = rng.normal(size=n).astype(np.float32)
        h["terminals"] = np.zeros(n, bool)
        timeouts = np.zeros(n, bool)
        timeouts[9] = True
        h["timeouts"] = timeouts


@pytest.mark.parametrize("env,dims,fits", [("hopper", (17, 6), "halfcheetah, walker2d"),
                                           ("walker2d", (11, 3), "hopper")])
def test_dataset_of_another_env_is_refused_at_load(tmp_path, env, dims, fits):
    f = tmp_path / "other.hdf5"
    _d4rl_file(f, *dims)
    with pytest.raises(ValueError) as err:
        load_offline_data(env, "medium", source="d4rl", path=f, root=tmp_path / "root", progress=False)
    message = str(err.value)
    assert f"observations of dim {dims[0]} and actions of dim {dims[1]}" in message
    assert f"it fits {fits}" in message and "\n" not in message
