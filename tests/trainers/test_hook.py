"""BiES through torchrl.trainers.Trainer: the hook tells the searcher, the trainer's state holds the search."""
import torch

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.es.core import BiES, BiESConfig
from torchrl_bies.es.problem import SMDPProblem
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import halfcheetah
from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation
from torchrl_bies.trainers.hook import make_es_trainer
from torchrl_bies.trainers.loop import ESLoop


def _loop(run_dir, log=None, config_key=None):
    torch.manual_seed(0)
    model = GaussianEnsemble(4, 2, num_members=3, num_elites=2, hidden=(8,), weight_decay=(0.0, 0.0))
    env = SMDPEnv(model, torch.randn(10, 4), halfcheetah, -1.0, 1.0, seed=0)
    policy = MLPPolicy(4, 2, hidden=(4,))
    problem = SMDPProblem(env, PolicyPopulation(policy), horizon=5, num_starts=2)
    searcher = BiES(policy.flat_parameters(), BiESConfig(num_pairs=4, num_elites=2, seed=0))
    fake_eval = lambda p: {"returns": [1.0], "score_mean": 1.0, "score_std": 0.0}  # noqa: E731
    return ESLoop(searcher, problem, policy, fake_eval, run_dir, score=lambda r: r, eval_every=2, progress=False,
                  log=log, config_key=config_key)


def test_trainer_runs_bies_and_matches_plain_loop(tmp_path):
    loop = _loop(tmp_path / "trainer")
    trainer = make_es_trainer(loop, iterations=3, progress=False)
    trainer.train()
    assert loop.searcher.iteration == 3 and len(loop.history) == 3
    state = trainer.state_dict()
    assert state["bies"]["searcher"]["iteration"] == 3
    plain = _loop(tmp_path / "plain")
    plain.run(3)
    assert torch.equal(plain.searcher.theta, loop.searcher.theta)
    assert [h["alpha"] for h in plain.history] == [h["alpha"] for h in loop.history]


def test_trainer_checkpoint_restores_search_state(tmp_path):
    loop = _loop(tmp_path / "a")
    make_es_trainer(loop, iterations=2, progress=False, save_trainer_file=tmp_path / "a" / "trainer.pt").train()
    other = _loop(tmp_path / "b")
    trainer = make_es_trainer(other, iterations=2, progress=False)
    trainer.load_from_file(tmp_path / "a" / "trainer.pt")
    assert other.searcher.iteration == 2 and torch.equal(other.searcher.theta, loop.searcher.theta)


def test_every_iteration_is_logged_and_resume_continues(tmp_path, caplog):
    steps = []
    loop = _loop(tmp_path / "r", log=lambda m, step: steps.append((step, m["alpha"])))
    make_es_trainer(loop, iterations=3, progress=False).train()
    assert [s for s, _ in steps] == [1, 2, 3]
    again = _loop(tmp_path / "r", log=lambda m, step: steps.append((step, m["alpha"])))
    with caplog.at_level("INFO", logger="torchrl_bies.trainers.loop"):
        trainer = make_es_trainer(again, iterations=5, progress=False)
        assert trainer.collected_frames == 3 * again.searcher.population_size
        trainer.train()
    assert [s for s, _ in steps] == [1, 2, 3, 4, 5]
    assert caplog.text.count("ES run resumes after iteration 3") == 1  # told once, though resume() runs twice


def test_checkpoint_of_another_config_is_refused(tmp_path):
    import pytest

    _loop(tmp_path / "c", config_key="aaa").run(1)
    other = _loop(tmp_path / "c", config_key="bbb")
    for _ in range(2):  # a retry on the same loop is refused too, not taken for a fresh start
        with pytest.raises(RuntimeError, match="another configuration; pass resume=false"):
            other.run(2)
