"""CPU-independent behaviour arithmetic: certified rounding against exact references, and the torch actor."""
import math
from fractions import Fraction

import numpy as np
import torch
from tensordict import TensorDict

from torchrl_bies.behavior.exact import ExactTanhNormalActor, _exact_head, rounded_affine
from torchrl_bies.policies.actor import ActorSpec, make_actor


def _reference(x, w, b):
    """fl32(fl64(exact)), from exact rationals."""
    out = np.empty((x.shape[0], w.shape[0]), np.float32)
    for i in range(x.shape[0]):
        for j in range(w.shape[0]):
            exact = sum(Fraction(float(a)) * Fraction(float(c)) for a, c in zip(x[i], w[j])) + Fraction(float(b[j]))
            out[i, j] = np.float32(float(exact))
    return out


def test_rounded_affine_is_the_exact_rounding_even_under_cancellation():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((6, 40)).astype(np.float32)
    w = rng.standard_normal((9, 40)).astype(np.float32)
    b = rng.standard_normal(9).astype(np.float32)
    # rows whose dot products nearly cancel: the fast path cannot certify them, the exact sum must answer
    w[0] = -w[1] * np.float32(1 + 2 ** -20)
    x[0] = x[1]
    np.testing.assert_array_equal(rounded_affine(x, w, b), _reference(x, w, b))


def test_rounded_affine_rounds_a_float32_tie_to_even():
    # 1 + 2^-24 is halfway between two float32: float64 holds it exactly, its float32 is 1.0 (ties to even)
    x = np.array([[1.0, 2.0 ** -24]], np.float32)
    w = np.ones((1, 2), np.float32)
    assert rounded_affine(x, w, np.zeros(1, np.float32))[0, 0] == np.float32(1.0)
    x = np.array([[1.0 + 2.0 ** -23, 2.0 ** -24]], np.float32)  # the tie above an odd float32: rounds up
    assert rounded_affine(x, w, np.zeros(1, np.float32))[0, 0] == np.float32(1.0 + 2.0 ** -22)


def test_relu_zeros_are_positive():
    out = rounded_affine(np.ones((1, 2), np.float32), -np.ones((3, 2), np.float32), np.zeros(3, np.float32), relu=True)
    assert (out == 0).all() and not np.signbit(out).any()


def _actor():
    torch.manual_seed(0)
    return make_actor(ActorSpec(obs_dim=5, act_dim=2, low=[-1.0, -2.0], high=[1.0, 0.5], hidden=(32, 32)))


def test_exact_actor_matches_the_torch_actor_and_ignores_the_batch():
    actor = _actor()
    net = ExactTanhNormalActor.from_actor(actor)
    rng = np.random.default_rng(1)
    obs, eps = rng.standard_normal((64, 5)), rng.standard_normal((64, 2))
    with torch.no_grad():
        td = actor.module[0](TensorDict(observation=torch.as_tensor(obs, dtype=torch.float32), batch_size=[64]))
        t = torch.tanh(td["loc"].double() + td["scale"].double() * torch.as_tensor(eps)).clamp(-1 + 1e-6, 1 - 1e-6)
        low, high = torch.tensor([-1.0, -2.0], dtype=torch.float64), torch.tensor([1.0, 0.5], dtype=torch.float64)
        ref = ((high + low) / 2 + (high - low) / 2 * t).numpy()
    out = net(obs, eps)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, ref, atol=2e-5)
    one_by_one = np.concatenate([net(obs[i:i + 1], eps[i:i + 1]) for i in range(64)])
    np.testing.assert_array_equal(one_by_one, out)


def test_head_fallback_agrees_with_the_certified_fast_path():
    net = ExactTanhNormalActor.from_actor(_actor())
    rng = np.random.default_rng(2)
    obs, eps = rng.standard_normal((40, 5)) * 3, rng.standard_normal((40, 2)) * 2
    out = net(obs, eps)
    h = obs.astype(np.float32)
    for k, layer in enumerate(net.layers):
        h = layer(h, relu=k < len(net.layers) - 1)
    for i in range(40):
        for j in range(2):
            slow = _exact_head(float(h[i, j]), float(h[i, 2 + j]), float(eps[i, j]), net.c, net.min_val,
                               net.scale_lb, net.lim, float(net.mid[j]), float(net.half[j]))
            assert slow == out[i, j], (i, j, slow, out[i, j])
    assert math.isclose(net.lim, 1 - 1e-6, rel_tol=1e-7)
