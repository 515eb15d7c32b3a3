"""Config factories: loggers of every backend log a scalar; unknown choices name the valid ones."""
import os
import re
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_bies.builders import make_logger, make_searcher
from torchrl_bies.config import CONFIG_DIR
from tests.logger_files import csv_scalars, tensorboard_scalars, wandb_history


@pytest.mark.parametrize("backend", ["csv", "tensorboard", "wandb"])
def test_loggers(backend, tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    logger = make_logger(OmegaConf.create({"backend": backend, "project": "t", "mode": "offline"}), tmp_path, "exp")
    logger.log_scalar("alpha", 0.5, step=1)
    if backend == "wandb":
        logger.experiment.finish()
    read = {"csv": lambda: csv_scalars(tmp_path, "alpha"), "tensorboard": lambda: tensorboard_scalars(tmp_path, "alpha"),
            "wandb": lambda: {row["step"]: row["alpha"] for row in wandb_history(tmp_path) if "alpha" in row}}
    assert read[backend]() == {1: 0.5}, os.listdir(tmp_path)  # the value itself, read back from the files


def test_unknown_choices():
    with pytest.raises(ValueError, match="valid choices: csv, wandb, tensorboard"):
        make_logger(OmegaConf.create({"backend": "mlflow"}), "/tmp", "x")
    import torch

    with pytest.raises(ValueError, match="valid choices: bies, como_cma_es"):
        make_searcher(OmegaConf.create({"searcher": "nes"}), torch.zeros(3), 0)


ALGOS = sorted(p.stem for p in (CONFIG_DIR / "algo").glob("*.yaml"))


@pytest.mark.parametrize("algo", ALGOS)
def test_every_algo_config_composes_and_builds_its_searcher(algo):
    """Each ``torchrl_bies/conf/algo/*.yaml`` composes under ``torchrl_bies/conf/config.yaml``, is named after its file, and its
    searcher is built and asked for one population."""
    import torch
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[f"algo={algo}"])
    assert cfg.algo.name == algo
    searcher = make_searcher(cfg.algo, torch.zeros(10), seed=0)
    assert searcher.ask().shape[-1] == 10


def test_the_parts_of_a_method_are_groups_a_user_swaps():
    """``algo/bc=none`` is Table 4's ablation as a swap: the same config as ``algo=bies_no_bc`` but the name;
    a choice that does not exist is refused naming the valid ones."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from hydra.errors import MissingConfigException

    conf = str(CONFIG_DIR)
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        swapped = compose("config", overrides=["algo=bies", "algo/bc=none"])
        ablation = compose("config", overrides=["algo=bies_no_bc"])
        assert swapped.algo.bc.enabled is False
        from torchrl_bies.builders import method_name

        assert method_name(swapped.algo) == method_name(ablation.algo) == "bies_no_bc"  # grouped as the ablation
        swapped.algo.name = ablation.algo.name
        assert swapped == ablation
        with pytest.raises(MissingConfigException, match="Available options in 'algo/bc'"):
            compose("config", overrides=["algo/bc=maybe"])
    from torchrl_bies.builders import make_bc_config, make_evaluator

    assert make_bc_config(ablation.algo.bc, seed=3).seed == 3 and make_bc_config(ablation.algo.bc, 3).steps == 20000
    assert callable(make_evaluator(ablation.algo.eval, "hopper", seed=10_003))


def test_the_ablations_of_the_default_differ_from_it_in_their_one_part():
    """``bies_no_bc`` and ``bies_fixed_alpha`` ablate the default ``bies`` (not the literal reading): each
    differs from it only in its name and the part it removes."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    conf = str(CONFIG_DIR)
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        default = OmegaConf.to_container(compose("config", overrides=["algo=bies"]).algo)
        for name, part in (("bies_no_bc", {"bc": {**default["bc"], "enabled": False}}),
                           ("bies_fixed_alpha", {"alpha": 0.5})):
            ablation = OmegaConf.to_container(compose("config", overrides=[f"algo={name}"]).algo)
            assert ablation == {**default, "name": name, **part}, name


def test_es_wp_sgd_is_es_wp_stepped_like_the_default():
    """The optimiser ablation (docs/results_preamble.md): ``es_wp``'s config with the default's optimiser, lr and
    gradient scaling, nothing else."""
    from pathlib import Path

    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        algo = {n: OmegaConf.to_container(compose("config", overrides=[f"algo={n}"]).algo)
                for n in ("bies", "es_wp", "es_wp_sgd")}
    stepping = {k: algo["bies"][k] for k in ("optimizer", "lr", "grad_normalization")}
    assert stepping == {"optimizer": "sgd", "lr": 0.01, "grad_normalization": "ars"}
    assert algo["es_wp_sgd"] == {**algo["es_wp"], "name": "es_wp_sgd", **stepping}


def test_a_run_from_before_holdout_unit_keeps_its_resume_key():
    """Generated data resolves ``holdout_unit: auto`` to ``rows``, which leaves the run key as it was, so runs
    checkpointed before the option existed still resume; Minari data (episodes) gets another key."""
    from omegaconf import OmegaConf

    from torchrl_bies.builders import run_config_key

    old = OmegaConf.create({"seed": 0, "data": {"source": "generated"}, "model": {"train": {"lr": 1e-3}}})
    new = OmegaConf.merge(old, {"model": {"train": {"holdout_unit": "auto"}}})
    assert run_config_key(new) == run_config_key(old)
    minari = OmegaConf.merge(new, {"data": {"source": "minari"}})
    assert run_config_key(minari) != run_config_key(OmegaConf.merge(old, {"data": {"source": "minari"}}))


def test_a_run_from_before_the_lr_schedule_and_fused_adam_keeps_its_resume_key():
    """The default config's new training options sit at their original values, so a run checkpointed before
    they existed resumes; a cosine schedule is another run."""
    from omegaconf import OmegaConf

    from torchrl_bies.builders import run_config_key

    old = OmegaConf.create({"seed": 0, "data": {"source": "generated"}, "model": {"train": {"lr": 1e-3}}})
    new = OmegaConf.merge(old, {"model": {"train": {"lr_schedule": "constant", "lr_min": 0.0, "fused_adam": False}}})
    assert run_config_key(new) == run_config_key(old)
    cosine = OmegaConf.merge(new, {"model": {"train": {"lr_schedule": "cosine"}}})
    assert run_config_key(cosine) != run_config_key(old)


def test_the_default_s_mdp_budget_is_gradient_steps_so_small_datasets_stop_by_early_stopping():
    """Issue #9, item 2: 1M rows (medium) train the 40 epochs they always did (the same cached S-MDPs), 3M rows
    (mixed) about the same gradient steps, and medium-replay's 60k rows are not cut by an epoch cap."""
    from torchrl_bies.builders import ensemble_configs

    model = OmegaConf.load(CONFIG_DIR / "model" / "default.yaml")
    _, train = ensemble_configs(model, 0, "generated")
    epochs = {n: train.epoch_budget(n).max_epochs for n in (60_000, 1_000_000, 3_000_000)}
    assert epochs[1_000_000] == 40 and epochs[3_000_000] == 13
    assert epochs[60_000] * -(-train.split(60_000)[0] // train.batch_size) > 0.99 * model.train.max_gradient_steps


def test_composite_parts_labels_a_generated_composite_and_refuses_data_that_is_not_its_parts():
    """medium-expert is medium's rows then expert's: the parts' lengths are each part's own (loaded with the
    same options) and sum to the composite's; a plain level is one part; rows of another dataset are refused,
    by their count or, at the same count, by the parts' first states."""
    from torchrl_bies.builders import composite_parts, make_offline_data
    from torchrl_bies.data import OfflineDataError

    composite = OmegaConf.load(CONFIG_DIR / "data" / "medium-expert.yaml")
    composite.num_steps = 600
    data = make_offline_data("hopper", composite, progress=False)
    parts = composite_parts("hopper", composite, data, progress=False)
    alone = {level: len(make_offline_data("hopper", OmegaConf.merge(composite, {"level": level}), progress=False))
             for level in ("medium", "expert")}
    assert parts == alone and sum(parts.values()) == len(data)
    medium = OmegaConf.merge(composite, {"level": "medium"})
    medium_data = make_offline_data("hopper", medium, progress=False)
    assert composite_parts("hopper", medium, medium_data, progress=False) == {"medium": len(medium_data)}
    with pytest.raises(OfflineDataError, match=r"is not the concatenation of its parts \{'medium': \d+, 'expert'"):
        composite_parts("hopper", composite, medium_data, progress=False)  # too few rows
    rows, dataset_id = data.data[torch.arange(len(data)).roll(1)], data.dataset_id

    class Shifted:  # the composite's rows shifted by one: the same length, other rows
        def __init__(self):
            self.data, self.dataset_id = rows, dataset_id

        def __len__(self):
            return rows.shape[0]

    other = Shifted()
    assert len(other) == len(data)  # refused by the parts' first states
    with pytest.raises(OfflineDataError, match="is not the concatenation of its parts"):
        composite_parts("hopper", composite, other, progress=False)


def test_a_resumed_run_logs_into_the_same_wandb_run_one_row_per_step(tmp_path, monkeypatch):
    """Two processes of one run (a resume) get one W&B run id; a metrics row is one ``log_metrics`` call."""
    from torchrl_bies.builders import logger_callback, wandb_run_id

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
    from torchrl_bies.builders import logger_callback

    logger = make_logger(OmegaConf.create({"backend": "csv"}), tmp_path, "exp")
    logger_callback(logger)({"alpha": 0.5, "J_r_mean": 3.0}, 2)
    files = {p.stem: p.read_text() for p in tmp_path.rglob("*.csv")}
    assert "2,0.5" in files["alpha"] and "2,3.0" in files["J_r_mean"], files


def test_start_run_checks_the_config_then_sets_threads_denormals_and_seeds(monkeypatch):
    """The scripts' first steps (bies.py, mopo.py, train_smdp.py): a bad value ends the process with one line
    before anything is set; a good config gets its threads, flushed denormals and every stream's seed."""
    from torchrl_bies import runtime
    from torchrl_bies.builders import start_run
    from torchrl_bies.config import experiment_config
    from torchrl_bies.seeding import run_seeds

    before = torch.get_num_threads()
    monkeypatch.setenv("OMP_NUM_THREADS", "")  # restored after the test (configure_threads exports it)
    monkeypatch.setenv("MKL_NUM_THREADS", "")
    with monkeypatch.context() as m:
        m.setattr(runtime, "configure_threads", lambda threads, jobs: pytest.fail("threads set"))
        with pytest.raises(SystemExit, match="^error: seed=-1: must be a non-negative integer$"):
            start_run(experiment_config("hopper", "medium", overrides=["seed=-1"]))
    try:
        threads, seeds = start_run(experiment_config("hopper", "medium", seed=4, overrides=["threads=2"]))
        assert threads == 2 == torch.get_num_threads() and seeds == run_seeds(4) and torch.initial_seed() == 4
        assert (torch.tensor([1e-39]) * 1.0).item() == 0.0  # denormals flushed
    finally:
        torch.set_num_threads(before)
        torch.set_flush_denormal(False)
