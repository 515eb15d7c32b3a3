"""A tiny ES run (3-member ensemble, 4 candidate pairs, a fake real-env evaluation) for the driver's tests."""
import pytest
import torch

from torchrl_bies.envs.smdp import SMDPEnv
from torchrl_bies.es.core import BiES, BiESConfig
from torchrl_bies.es.problem import SMDPProblem
from torchrl_bies.models.ensemble import GaussianEnsemble
from torchrl_bies.models.termination import halfcheetah
from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation
from torchrl_bies.trainers.loop import ESLoop


@pytest.fixture
def make_loop():
    """``make_loop(run_dir, log=None, config_key=None, hidden=(8,))``: a fresh tiny :class:`ESLoop` (the same one
    each call; ``hidden``: the ensemble's layers)."""
    def make(run_dir, log=None, config_key=None, hidden=(8,)):
        torch.manual_seed(0)
        model = GaussianEnsemble(4, 2, num_members=3, num_elites=2, hidden=hidden, weight_decay=(0.0,) * (len(hidden) + 1))
        env = SMDPEnv(model, torch.randn(10, 4), halfcheetah, -1.0, 1.0, seed=0)
        policy = MLPPolicy(4, 2, hidden=(4,))
        problem = SMDPProblem(env, PolicyPopulation(policy), horizon=5, num_starts=2)
        searcher = BiES(policy.flat_parameters(), BiESConfig(num_pairs=4, num_elites=2, seed=0))
        fake_eval = lambda p: {"returns": [1.0], "score_mean": 1.0, "score_std": 0.0}  # noqa: E731
        return ESLoop(searcher, problem, policy, fake_eval, run_dir, score=lambda r: r, eval_every=2,
                      progress=False, log=log, config_key=config_key)

    return make
