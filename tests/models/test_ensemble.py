"""GaussianEnsemble: shapes, member-vectorised forward == per-member loop, log-variance bounds."""
import torch
import torch.nn.functional as F

from torchrl_bies.models.ensemble import GaussianEnsemble


def _member_forward(model, m, x):
    """Member ``m`` on its own, with plain matmuls."""
    h = (x - model.input_mean) / model.input_std
    for layer in model.layers:
        h = F.silu(h @ layer.weight[m] + layer.bias[m, 0])
    out = h @ model.head.weight[m] + model.head.bias[m, 0]
    mean, logvar = out.chunk(2, dim=-1)
    logvar = model.max_logvar[0, 0] - F.softplus(model.max_logvar[0, 0] - logvar)
    logvar = model.min_logvar[0, 0] + F.softplus(logvar - model.min_logvar[0, 0])
    return mean, logvar


def test_vectorised_forward_equals_member_loop():
    torch.manual_seed(0)
    model = GaussianEnsemble(11, 3)  # defaults: 7 members, 4x200
    model.set_input_stats(torch.randn(100, 14) * 3 + 1)
    obs, act = torch.randn(64, 11), torch.randn(64, 3)
    mean, logvar = model(obs, act)
    assert mean.shape == logvar.shape == (7, 64, 12)
    x = torch.cat([obs, act], -1)
    for m in range(7):
        mm, lv = _member_forward(model, m, x)
        torch.testing.assert_close(mean[m], mm, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(logvar[m], lv, atol=1e-5, rtol=1e-5)


def test_per_member_inputs_and_bounds():
    model = GaussianEnsemble(4, 2, num_members=3, num_elites=2, hidden=(8,), weight_decay=(0.0, 0.0))
    mean, logvar = model(torch.randn(3, 5, 4) * 100, torch.randn(3, 5, 2))
    assert mean.shape == (3, 5, 5)
    assert (logvar <= model.max_logvar + 1e-3).all() and (logvar >= model.min_logvar - 1e-3).all()


def test_weight_decay_per_layer():
    model = GaussianEnsemble(4, 2, num_members=2, num_elites=1, hidden=(8, 8), weight_decay=(1.0, 0.0, 0.0))
    expected = model.layers[0].weight.pow(2).sum() / 2
    torch.testing.assert_close(model.weight_decay_loss(), expected)
