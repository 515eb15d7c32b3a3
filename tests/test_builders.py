"""Config factories: loggers of every backend log a scalar; unknown choices name the valid ones."""
import os

import pytest
from omegaconf import OmegaConf

from torchrl_bies.builders import make_logger, make_searcher


@pytest.mark.parametrize("backend", ["csv", "tensorboard", "wandb"])
def test_loggers(backend, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = make_logger(OmegaConf.create({"backend": backend, "project": "t", "mode": "offline"}), tmp_path, "exp")
    logger.log_scalar("alpha", 0.5, step=1)
    if backend == "wandb":
        logger.experiment.finish()
    assert any(tmp_path.rglob("*")), os.listdir(tmp_path)


def test_unknown_choices():
    with pytest.raises(ValueError, match="valid choices: csv, wandb, tensorboard"):
        make_logger(OmegaConf.create({"backend": "mlflow"}), "/tmp", "x")
    import torch

    with pytest.raises(ValueError, match="valid choices: bies, como_cma_es"):
        make_searcher(OmegaConf.create({"searcher": "nes"}), torch.zeros(3), 0)
