"""MuJoCo's warnings as Python warnings: shown once, filterable, never a file in the working directory."""
import warnings

import mujoco
import pytest
import torch

from torchrl_bies.behavior.sac import make_gym_env
from torchrl_bies.evaluation.real_env import evaluate_policy
from torchrl_bies.tasks import MujocoWarning, gym_make, mujoco_warnings

#: a model MuJoCo 4.0 compiles with a deprecation warning (the attribute Gymnasium's HalfCheetah-v5 uses)
DEPRECATED = ('<mujoco><compiler settotalmass="1"/><worldbody><body><freejoint/><geom size="1"/></body>'
              '</worldbody></mujoco>')


def test_a_block_raises_each_mujoco_warning_once_and_restores_the_handler():
    previous = []

    def handler(message):
        previous.append(message)

    mujoco.set_mju_user_warning(handler)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            with mujoco_warnings():
                mujoco.MjModel.from_xml_string(DEPRECATED)
                mujoco.MjModel.from_xml_string(DEPRECATED)
        assert [w.category for w in caught] == [MujocoWarning]
        assert "settotalmass" in str(caught[0].message)
        assert mujoco.get_mju_user_warning() is handler
        assert previous == []  # the block's warnings went to Python, not to the handler before it
        mujoco.MjModel.from_xml_string(DEPRECATED)
        assert len(previous) == 1  # and after the block MuJoCo's warnings reach that handler again
    finally:
        mujoco.set_mju_user_warning(None)


def test_an_error_filter_raises_in_python_instead_of_aborting_the_process():
    # raised inside MuJoCo's C callback, the warning would terminate the interpreter (libc++abi)
    with warnings.catch_warnings():
        warnings.simplefilter("error", MujocoWarning)
        with pytest.raises(MujocoWarning, match="settotalmass"):
            with mujoco_warnings():
                mujoco.MjModel.from_xml_string(DEPRECATED)
    assert mujoco.get_mju_user_warning() is None


def test_a_block_that_raises_propagates_its_own_exception_and_restores_the_handler():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("error", MujocoWarning)  # a warning raised on the way out would mask the KeyError
        with pytest.raises(KeyError, match="boom"):
            with mujoco_warnings():
                mujoco.MjModel.from_xml_string(DEPRECATED)
                raise KeyError("boom")
    assert caught == []
    assert mujoco.get_mju_user_warning() is None


def test_halfcheetah_warns_in_python_and_writes_no_mujoco_log(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.warns(MujocoWarning, match="settotalmass") as caught:
        gym_make("halfcheetah").close()
    assert caught[0].filename == __file__  # it points at gym_make's caller, so a filter by module can reach it
    with pytest.warns(MujocoWarning, match="settotalmass"):
        make_gym_env("halfcheetah").close()  # the TorchRL GymEnv of behaviour training
    policy = torch.nn.Linear(17, 6)
    with pytest.warns(MujocoWarning, match="settotalmass"):
        out = evaluate_policy("halfcheetah", policy, episodes=2, max_steps=5)
    assert len(out["returns"]) == 2
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
