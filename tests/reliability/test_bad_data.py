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


def test_observations_beyond_float32_are_refused_at_load(tmp_path):
    from torchrl_bies.data import OfflineDataError

    f = tmp_path / "huge.hdf5"
    _d4rl_file(f, 11, 3)
    with h5py.File(f, "a") as h:
        obs = h["observations"][:]
        obs[3, 2] = 1e30  # finite, but its square overflows: obs_var = inf
        del h["observations"]
        h["observations"] = obs
    with pytest.raises(OfflineDataError, match="observation var is not finite"):
        load_offline_data("hopper", "medium", source="d4rl", path=f, root=tmp_path / "root", progress=False)


def test_an_ensemble_with_nan_weights_is_refused(tmp_path):
    import torch

    from torchrl_bies.models import GaussianEnsemble, load_ensemble
    from torchrl_bies.models.cache import save_ensemble

    model = GaussianEnsemble(3, 1, num_members=2, num_elites=1, hidden=(4,), weight_decay=(0.0, 0.0))
    with torch.no_grad():
        next(model.parameters()).fill_(float("nan"))
    save_ensemble(tmp_path / "m" / "ensemble.pt", model, {})
    with pytest.raises(ValueError, match="non-finite weights in .*delete its folder"):
        load_ensemble(tmp_path / "m" / "ensemble.pt")


def test_minari_dataset_without_reference_scores_says_so(tmp_path, caplog):
    import json

    from torchrl_bies.behavior.collect import RandomBehavior, collect_episodes
    from torchrl_bies.data.minari_io import write_minari_dataset

    root = tmp_path / "root"
    episodes = collect_episodes("hopper", RandomBehavior(), num_steps=200, seed=0, num_envs=2, progress=False)
    folder = write_minari_dataset("t/hopper/noref-v0", episodes, root / "minari", "hopper", (0.0, 1.0))
    meta_path = folder / "data" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    meta.pop("ref_min_score"), meta.pop("ref_max_score")
    meta_path.write_text(json.dumps(meta))
    data = load_offline_data("hopper", "medium", source="minari", dataset_id="t/hopper/noref-v0", root=root,
                             progress=False)
    assert data.stats.ref_source == "d4rl (dataset has no reference scores)"
    assert "has no ref_min_score/ref_max_score" in caplog.text


def test_minari_dataset_of_the_other_17_6_env_is_refused(tmp_path):
    """walker2d and halfcheetah share their dims: the dataset's recorded env tells them apart."""
    from torchrl_bies.data import OfflineDataError
    from torchrl_bies.behavior.collect import RandomBehavior, collect_episodes
    from torchrl_bies.data.minari_io import write_minari_dataset

    root = tmp_path / "root"
    episodes = collect_episodes("walker2d", RandomBehavior(), num_steps=100, seed=0, num_envs=2, progress=False)
    write_minari_dataset("t/walker2d/x-v0", episodes, root / "minari", "walker2d", (0.0, 1.0))
    with pytest.raises(OfflineDataError, match="recorded on Walker2d-v5, not HalfCheetah-v5: use env=walker2d"):
        load_offline_data("halfcheetah", "medium", source="minari", dataset_id="t/walker2d/x-v0", root=root,
                          progress=False)


def test_generate_datasets_refuses_zero_envs(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "examples" / "generate_datasets.py"
    proc = subprocess.run([sys.executable, str(script), "--num-envs", "0", "--root", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0 and "--num-envs must be a positive integer, got 0" in proc.stderr
