"""The BiES policy: an MLP on normalised states with actions squashed to the bounds, and its population view.

``a = low + (tanh(f_θ(diag(Σ)^{-1/2}(s − μ))) + 1) (high − low) / 2`` with μ, Σ
the dataset's state mean and variance. θ ∈ R^d is the flat parameter vector
(:meth:`MLPPolicy.flat_parameters`); :class:`PolicyPopulation` evaluates P
parameter vectors at once with one batched matmul per layer (no Python loop
over candidates).

Example:
    >>> import torch
    >>> policy = MLPPolicy(11, 3, hidden=(8,), low=-1.0, high=1.0)
    >>> pop = PolicyPopulation(policy)
    >>> theta = policy.flat_parameters().expand(4, -1)       # 4 identical candidates
    >>> obs = torch.randn(4, 5, 11)
    >>> actions = pop(theta, obs)                             # [P, B, act_dim]
    >>> torch.allclose(actions[2], policy(obs[2]), atol=1e-6)
    True
"""
from __future__ import annotations

import torch
from torch import nn

__all__ = ["MLPPolicy", "PolicyPopulation"]

_ACTIVATIONS = {"tanh": torch.tanh, "relu": torch.relu, "silu": nn.functional.silu}


class MLPPolicy(nn.Module):
    """A deterministic MLP policy with state normalisation and bounded actions.

    Args:
        obs_dim: state size.
        act_dim: action size.
        hidden: hidden widths.
        low: lower action bound (scalar or ``[act_dim]``).
        high: upper action bound.
        activation: ``tanh`` (default), ``relu`` or ``silu``.
        obs_mean: state mean μ (default 0).
        obs_var: state variance diag(Σ) (default 1).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=(64, 64), low=-1.0, high=1.0, activation: str = "tanh",
                 obs_mean: torch.Tensor | None = None, obs_var: torch.Tensor | None = None):
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; valid choices: {', '.join(_ACTIVATIONS)}")
        self.obs_dim, self.act_dim, self.hidden, self.activation = obs_dim, act_dim, tuple(hidden), activation
        sizes = [obs_dim, *hidden, act_dim]
        self.layers = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.register_buffer("obs_mean", torch.zeros(obs_dim) if obs_mean is None else obs_mean.float().clone())
        var = torch.ones(obs_dim) if obs_var is None else obs_var.float().clone()
        self.register_buffer("obs_scale", var.clamp_min(1e-8).rsqrt())
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32).expand(act_dim).clone())
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32).expand(act_dim).clone())

    @property
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def squash(self, out: torch.Tensor) -> torch.Tensor:
        return self.low + (torch.tanh(out) + 1) * (self.high - self.low) / 2

    def normalize(self, obs: torch.Tensor) -> torch.Tensor:
        """The state as the network sees it: ``(obs - μ) / sqrt(diag(Σ))``, the dataset's statistics."""
        return (obs - self.obs_mean) * self.obs_scale

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = self.normalize(obs)
        act = _ACTIVATIONS[self.activation]
        for layer in self.layers[:-1]:
            h = act(layer(h))
        return self.squash(self.layers[-1](h))

    def flat_parameters(self) -> torch.Tensor:
        """θ: all weights and biases, layer by layer (weight as ``[in, out]``, then bias)."""
        return torch.cat([t for layer in self.layers for t in (layer.weight.t().reshape(-1), layer.bias)]).detach()

    @torch.no_grad()
    def load_flat_parameters(self, theta: torch.Tensor) -> None:
        """Writes θ (layout of :meth:`flat_parameters`) into the layers."""
        if theta.numel() != self.num_parameters:
            raise ValueError(f"theta has {theta.numel()} entries, the policy has {self.num_parameters} parameters")
        i = 0
        for layer in self.layers:
            n_in, n_out = layer.in_features, layer.out_features
            layer.weight.copy_(theta[i:i + n_in * n_out].reshape(n_in, n_out).t())
            i += n_in * n_out
            layer.bias.copy_(theta[i:i + n_out])
            i += n_out


class PolicyPopulation(nn.Module):
    """P candidate parameter vectors of one :class:`MLPPolicy` architecture, evaluated together.

    ``forward(theta [P, d], obs [P, B, obs_dim]) -> actions [P, B, act_dim]``; row
    group ``p`` of the batch is acted on by candidate ``p``.
    """

    def __init__(self, policy: MLPPolicy):
        super().__init__()
        self.policy = policy
        self.shapes = [(layer.in_features, layer.out_features) for layer in policy.layers]

    def unflatten(self, theta: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """``[(W [P, in, out], b [P, 1, out]), ...]`` views of a ``[P, d]`` population."""
        P, i, out = theta.shape[0], 0, []
        for n_in, n_out in self.shapes:
            w = theta[:, i:i + n_in * n_out].reshape(P, n_in, n_out)
            i += n_in * n_out
            b = theta[:, i:i + n_out].reshape(P, 1, n_out)
            i += n_out
            out.append((w, b))
        return out

    def forward(self, theta: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        p = self.policy
        h = (obs - p.obs_mean) * p.obs_scale
        act = _ACTIVATIONS[p.activation]
        params = self.unflatten(theta)
        for w, b in params[:-1]:
            h = act(torch.baddbmm(b, h, w))
        w, b = params[-1]
        return p.squash(torch.baddbmm(b, h, w))
