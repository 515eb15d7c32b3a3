"""COMO-CMA-ES baseline: runs, returns a front of non-dominated points, selection rules."""
import pytest
import torch

from torchrl_bies.es.como import ComoCMAES, ComoConfig


def _objectives(x):
    return -(x - 1).pow(2).sum(-1), -(x + 1).pow(2).sum(-1)


def test_two_iterations_give_non_dominated_front():
    es = ComoCMAES(torch.zeros(6), ComoConfig(num_kernels=4, sigma0=0.3, popsize=5, seed=0))
    for _ in range(2):
        x = es.ask()
        assert x.shape[0] % 2 == 0 and x.shape[0] == es.population_size
        info = es.tell(*_objectives(x))
    front = es.front()
    jr, jq = front["J_r"], front["J_q"]
    assert len(jr) >= 1 and info["front_size"] == len(jr)
    for i in range(len(jr)):  # no front point is dominated by another
        for j in range(len(jr)):
            if i != j:
                assert not (jr[j] >= jr[i] and jq[j] >= jq[i] and (jr[j] > jr[i] or jq[j] > jq[i]))
    assert front["theta"].shape == (len(jr), 6)


@pytest.mark.parametrize("rule", ["knee", "max_return", "max_certainty"])
def test_selection_rules(rule):
    es = ComoCMAES(torch.zeros(3), ComoConfig(num_kernels=4, sigma0=0.5, popsize=6, select=rule, seed=2))
    for _ in range(4):
        es.tell(*_objectives(es.ask()))
    front, theta = es.front(), es.theta
    k = [i for i in range(len(front["J_r"])) if torch.equal(front["theta"][i], theta)][0]
    if rule == "max_return":
        assert front["J_r"][k] == front["J_r"].max()
    if rule == "max_certainty":
        assert front["J_q"][k] == front["J_q"].max()
    with pytest.raises(ValueError, match="valid choices: knee, max_return, max_certainty"):
        ComoConfig(select="random")


def test_resume_is_exact():
    cfg = ComoConfig(num_kernels=3, sigma0=0.3, popsize=4, seed=5)
    full = ComoCMAES(torch.zeros(4), cfg)
    for _ in range(4):
        full.tell(*_objectives(full.ask()))
    part = ComoCMAES(torch.zeros(4), cfg)
    for _ in range(2):
        part.tell(*_objectives(part.ask()))
    import pickle

    state = pickle.loads(pickle.dumps(part.state_dict()))
    import numpy as np

    np.random.seed(123)  # anything else drawing from NumPy meanwhile must not matter
    resumed = ComoCMAES(torch.zeros(4), cfg)
    resumed.load_state_dict(state)
    for _ in range(2):
        resumed.tell(*_objectives(resumed.ask()))
    assert torch.equal(resumed.theta, full.theta)
