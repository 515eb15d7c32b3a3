"""``torchrl_bies.make_smdp_env("hopper", level, seed=k)``: the main job's S-MDP in one call, from the package's
configs (:mod:`torchrl_bies.experiment`)."""
import warnings

import pytest
import torch
from torchrl.envs.utils import check_env_specs

from torchrl_bies import make_smdp_env
from torchrl_bies.envs import SMDPEnv
from torchrl_bies.models.cache import SMDPNotTrainedError, SMDPTrainingWarning

TINY = ["+experiment=quick", "model=tiny", "data.num_steps=2000", "progress=false"]


def test_one_call_refuses_or_announces_a_training_then_loads_it(monkeypatch, tmp_path):
    monkeypatch.setenv("TORCHRL_BIES_DATA", str(tmp_path / "root"))
    with pytest.raises(SMDPNotTrainedError, match=r"hopper.*train='never'.*examples/train_smdp.py"):
        make_smdp_env("hopper", "random", seed=0, overrides=TINY, train="never", progress=False)
    with pytest.warns(SMDPTrainingWarning, match="training the S-MDP of .*hopper.*20-65 minutes"):
        env = make_smdp_env("hopper", "random", seed=0, overrides=TINY, batch_size=[4], max_steps=20,
                            progress=False)
    assert isinstance(env, SMDPEnv) and env.batch_size == torch.Size([4])
    check_env_specs(env)
    td = env.rollout(25, break_when_any_done=False)
    assert td.shape == torch.Size([4, 25]) and td["next", "step_count"].max() <= 20  # the time limit passed on
    with warnings.catch_warnings():
        warnings.simplefilter("error", SMDPTrainingWarning)  # now cached: loaded, never trained again
        again = make_smdp_env("hopper", "random", seed=0, overrides=TINY, train="never", progress=False)
    assert all(torch.equal(a, b) for a, b in zip(env.state_dict().values(), again.state_dict().values()))


def test_one_call_checks_its_arguments_before_any_work(monkeypatch, tmp_path):
    monkeypatch.setenv("TORCHRL_BIES_DATA", str(tmp_path / "root"))
    with pytest.raises(ValueError, match="train='sometimes': valid choices: auto, never"):
        make_smdp_env("hopper", "random", overrides=TINY, train="sometimes", progress=False)
    with pytest.raises(TypeError, match="a dataset level"):
        make_smdp_env("hopper", 3)
    with pytest.raises(Exception, match="epic"):  # Hydra names the unknown level and the valid ones
        make_smdp_env("hopper", "epic")
    assert not (tmp_path / "root").exists()  # no dataset was generated for any of them


def test_the_env_layer_names_the_one_call_instead_of_composing_configs():
    """``torchrl_bies.envs.make_smdp_env`` builds on a model and a dataset only: composing the experiments'
    configs is the layer above's (an import of builders from envs made a circle)."""
    from torchrl_bies.envs import make_smdp_env as on_a_model

    with pytest.raises(TypeError, match=r"torchrl_bies.make_smdp_env\('hopper', 'random', seed=k\)"):
        on_a_model("hopper", "random")
