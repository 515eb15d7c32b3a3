"""A script's first steps: a bad config refused in one line before any is taken."""
import pytest
import torch

from torchrl_bies import refusals
from torchrl_bies.refusals import start_run


def test_start_run_checks_the_config_then_sets_threads_denormals_and_seeds(monkeypatch):
    """The scripts' first steps (bies.py, mopo.py, train_smdp.py): a bad value ends the process with one line
    before anything is set; a good config gets its threads, flushed denormals and every stream's seed."""
    from torchrl_bies.config import experiment_config
    from torchrl_bies.seeding import run_seeds

    before = torch.get_num_threads()
    monkeypatch.setenv("OMP_NUM_THREADS", "")  # restored after the test (configure_threads exports it)
    monkeypatch.setenv("MKL_NUM_THREADS", "")
    with monkeypatch.context() as m:
        m.setattr(refusals, "configure_threads", lambda threads, jobs: pytest.fail("threads set"))
        with pytest.raises(SystemExit, match="^error: seed=-1: must be a non-negative integer$"):
            start_run(experiment_config("hopper", "medium", overrides=["seed=-1"]))
    try:
        threads, seeds = start_run(experiment_config("hopper", "medium", seed=4, overrides=["threads=2"]))
        assert threads == 2 == torch.get_num_threads() and seeds == run_seeds(4) and torch.initial_seed() == 4
        assert (torch.tensor([1e-39]) * 1.0).item() == 0.0  # denormals flushed
    finally:
        torch.set_num_threads(before)
        torch.set_flush_denormal(False)


def test_an_added_key_is_refused_unless_a_shipped_config_of_its_group_has_it():
    import pytest

    from torchrl_bies.config import experiment_config
    from torchrl_bies.refusals import refuse_added_keys
    from torchrl_bies.validation import ConfigError

    cfg = experiment_config("hopper", "medium", overrides=["algo=bies_paper"])
    # lcb_k: set by the LCB variants; bc.steps, eval.every: the algo's sub-groups; a group; Hydra's own
    refuse_added_keys(["+algo.lcb_k=1.0", "+algo.bc.steps=5", "+experiment=quick", "+hydra.job.chdir=false"], cfg)
    for typo in ("+algo.sigmaa=0.1", "+model.train.lrr=1e-3", "+data.num_step=10"):
        with pytest.raises(ConfigError, match=r"which the config does not have \(a typo\?\)"):
            refuse_added_keys([typo], cfg)  # (Hydra would have added the key: the check reads the override)
