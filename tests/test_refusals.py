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
