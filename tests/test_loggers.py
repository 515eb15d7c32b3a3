"""Loggers of every backend log a scalar (read back from their files); one W&B run per run; a metrics row is
one call; an unknown backend names the valid ones."""
import os
import re

import pytest
from omegaconf import OmegaConf

from torchrl_bies.loggers import logger_callback, make_logger, wandb_run_id
from tests.logger_files import csv_scalars, tensorboard_scalars, wandb_history


@pytest.mark.parametrize("backend", ["csv", "tensorboard", "wandb"])
def test_loggers(backend, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = make_logger(OmegaConf.create({"backend": backend, "project": "t", "mode": "offline"}), tmp_path, "exp")
    logger.log_scalar("alpha", 0.5, step=1)
    if backend == "wandb":
        logger.experiment.finish()
    if backend == "tensorboard":
        logger.experiment.flush()  # SummaryWriter writes its event file from a queue: flushed, not yet on disk
    read = {"csv": lambda: csv_scalars(tmp_path, "alpha"), "tensorboard": lambda: tensorboard_scalars(tmp_path, "alpha"),
            "wandb": lambda: {row["step"]: row["alpha"] for row in wandb_history(tmp_path) if "alpha" in row}}
    assert read[backend]() == {1: 0.5}, os.listdir(tmp_path)  # the value itself, read back from the files


def test_a_resumed_run_logs_into_the_same_wandb_run_one_row_per_step(tmp_path, monkeypatch):
    """Two processes of one run (a resume) get one W&B run id; a metrics row is one ``log_metrics`` call."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = OmegaConf.create({"backend": "wandb", "project": "t", "mode": "offline"})
    run_id = wandb_run_id(tmp_path, "key")
    for _ in range(2):
        logger = make_logger(cfg, tmp_path, "exp", run_id=run_id)
        calls = []
        logger.log_metrics = lambda metrics, step, _f=logger.log_metrics: (calls.append(step), _f(metrics, step))
        logger_callback(logger)({"alpha": 0.5, "J_r_mean": 3.0}, 1)
        assert calls == [1]
        logger.experiment.finish()
    runs = [p.name for p in tmp_path.rglob("offline-run-*")]
    # one folder per process, each of the same run id (W&B adds "-1" to the second when both start in one second)
    assert len(runs) == 2 and all(re.fullmatch(rf"offline-run-\d{{8}}_\d{{6}}-{run_id}(-\d+)?", r) for r in runs), runs


def test_logger_callback_on_csv_writes_every_metric(tmp_path):
    logger = make_logger(OmegaConf.create({"backend": "csv"}), tmp_path, "exp")
    logger_callback(logger)({"alpha": 0.5, "J_r_mean": 3.0}, 2)
    files = {p.stem: p.read_text() for p in tmp_path.rglob("*.csv")}
    assert "2,0.5" in files["alpha"] and "2,3.0" in files["J_r_mean"], files


def test_an_unknown_backend_names_the_valid_ones():
    with pytest.raises(ValueError, match="valid choices: csv, wandb, tensorboard"):
        make_logger(OmegaConf.create({"backend": "mlflow"}), "/tmp", "x")


def test_jobs_of_one_process_log_into_wandb_runs_of_their_own(tmp_path, monkeypatch):
    """A sequential multirun makes one logger per job in one process: each job's metrics go to its own W&B run
    (W&B would hand the second job the first job's run, still open, and log both curves into it)."""
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = OmegaConf.create({"backend": "wandb", "project": "t", "mode": "offline"})
    ids = []
    for job in range(2):
        logger = make_logger(cfg, tmp_path / f"job{job}", f"exp{job}", run_id=wandb_run_id(tmp_path / f"job{job}", "k"))
        logger_callback(logger)({"alpha": float(job)}, 1)
        ids.append(logger.experiment.id)
    logger.experiment.finish()
    assert ids == [wandb_run_id(tmp_path / f"job{j}", "k") for j in range(2)]
    for job in range(2):
        rows = [row for row in wandb_history(tmp_path / f"job{job}") if "alpha" in row]
        assert [(row["step"], row["alpha"]) for row in rows] == [(1, float(job))], (job, rows)
    assert "WANDB_MODE" not in os.environ  # nothing left for the next job to read


def test_the_configured_wandb_mode_wins_over_the_environment(monkeypatch):
    from torchrl_bies.loggers import wandb_mode

    monkeypatch.setenv("WANDB_MODE", "offline")
    assert wandb_mode("disabled") == "disabled" and wandb_mode("online") == "online"
    assert wandb_mode(None) == "offline"
    monkeypatch.setenv("WANDB_MODE", "dryrun")  # W&B's old name (TorchRL's offline logger sets it)
    assert wandb_mode(None) == "offline"
    monkeypatch.delenv("WANDB_MODE")
    assert wandb_mode(None) == "offline"
    monkeypatch.setenv("WANDB_MODE", "sometimes")
    with pytest.raises(ValueError, match="valid choices: online, offline, disabled"):
        wandb_mode(None)


def test_wandb_next_step_is_one_past_the_last_logged_iteration(tmp_path, monkeypatch):
    """Not W&B's row counter (``run.step``, which a summary row moves too): the iteration TorchRL logs as
    ``step``; a resumed run replays its history from there (:func:`replay_history`'s ``from_step``)."""
    from torchrl_bies.loggers import wandb_next_step

    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = make_logger(OmegaConf.create({"backend": "wandb", "project": "t", "mode": "offline"}), tmp_path, "exp")
    assert wandb_next_step(logger) == 1
    for step in (1, 2, 3):
        logger_callback(logger)({"alpha": 0.5}, step)
    for _ in range(2):  # summary rows at the last iteration's step (a rerun's, a longer run's)
        logger.log_metrics({"summary/final_score": 1.0}, step=3)
    assert wandb_next_step(logger) == 4 and logger.experiment.step == 5  # W&B's counter: 5 rows
    logger.experiment.finish()
    assert wandb_next_step(make_logger(OmegaConf.create({"backend": "csv"}), tmp_path, "exp")) is None
