"""Shared fixtures: every test writes under a temporary data root, never the user cache."""
import os

import pytest

import torchrl_bies  # noqa: F401  (before torch: MKL's dispatch, torchrl_bies.mkl_dispatch, as in every script)
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture(autouse=True, scope="session")
def _data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data_root")
    old = os.environ.get("TORCHRL_BIES_DATA")
    os.environ["TORCHRL_BIES_DATA"] = str(root)
    os.environ["TORCHRL_BIES_MODEL_STORE"] = "none"  # tests train their own S-MDPs, never load shipped ones
    yield root
    if old is None:
        os.environ.pop("TORCHRL_BIES_DATA", None)
    else:
        os.environ["TORCHRL_BIES_DATA"] = old


@pytest.fixture
def root(tmp_path):
    """A fresh data root for one test."""
    return tmp_path / "root"
