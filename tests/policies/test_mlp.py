"""MLP policy and its population view."""
import pytest
import torch

from torchrl_bies.policies.mlp import MLPPolicy, PolicyPopulation


def test_population_forward_equals_per_candidate_forward():
    torch.manual_seed(0)
    policy = MLPPolicy(11, 3, hidden=(16, 16), low=torch.tensor([-1.0, -0.5, 0.0]), high=torch.tensor([1.0, 0.5, 2.0]),
                       obs_mean=torch.randn(11), obs_var=torch.rand(11) + 0.1)
    pop = PolicyPopulation(policy)
    theta = policy.flat_parameters() + 0.1 * torch.randn(6, policy.num_parameters)
    obs = torch.randn(6, 9, 11)
    actions = pop(theta, obs)
    single = MLPPolicy(11, 3, hidden=(16, 16), low=policy.low, high=policy.high,
                       obs_mean=policy.obs_mean, obs_var=policy.obs_scale.pow(-2))
    for p in range(6):
        single.load_flat_parameters(theta[p])
        torch.testing.assert_close(actions[p], single(obs[p]), atol=1e-5, rtol=1e-5)
    assert (actions >= policy.low).all() and (actions <= policy.high).all()


def test_flat_parameters_roundtrip_and_errors():
    policy = MLPPolicy(4, 2, hidden=(5,))
    theta = torch.arange(policy.num_parameters, dtype=torch.float32)
    policy.load_flat_parameters(theta)
    assert torch.equal(policy.flat_parameters(), theta)
    with pytest.raises(ValueError, match="theta has 3 entries"):
        policy.load_flat_parameters(torch.zeros(3))
    with pytest.raises(ValueError, match="valid choices: tanh, relu, silu"):
        MLPPolicy(4, 2, activation="gelu")
