"""``GaussianEnsemble``: E Gaussian dynamics models computed together, one batched matmul per layer.

Each member maps a standardised ``(s, a)`` to a diagonal Gaussian over
``[Δs, r]``. Members are stacked along a leading dimension: a layer holds
weights ``[E, in, out]`` and runs as one batched matmul (``torch.bmm``) on inputs ``[E, B, in]``;
no Python loop over members. The log-variance is softly bounded by learned
``max_logvar`` / ``min_logvar`` (PETS/MOPO), regularised by
``0.01 (Σ max_logvar − Σ min_logvar)``.

Example:
    >>> import torch
    >>> model = GaussianEnsemble(obs_dim=11, act_dim=3, num_members=7, hidden=(32, 32),
    ...                          weight_decay=(0.0, 0.0, 0.0))
    >>> mean, logvar = model(torch.zeros(5, 11), torch.zeros(5, 3))
    >>> mean.shape, logvar.shape            # [members, batch, obs_dim + 1]
    (torch.Size([7, 5, 12]), torch.Size([7, 5, 12]))
"""
from __future__ import annotations

import dataclasses
import math
import threading

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["EnsembleLinear", "GaussianEnsemble", "EnsembleConfig", "Workspace"]


class Workspace:
    """Buffers reused from call to call, for computations without autograd (a simulator's step).

    ``buffer(name, shape, like)`` is a contiguous tensor of ``shape`` (``like``'s device and dtype) over a
    flat buffer that is kept and grown as needed, so that a step allocates no large tensor: on CPU each
    large allocation is fresh pages from the OS, and their page faults cost more than the arithmetic of
    the elementwise ops that fill them. A buffer is valid until the next request of its name, so never
    return one to a caller. Each thread has its own buffers (two threads may step one model at once);
    a pickled or copied workspace starts empty. The buffers are normal tensors, not inference tensors,
    so that steps inside and outside ``torch.inference_mode`` may share them.

    >>> work = Workspace()
    >>> a = work.buffer("x", (2, 3), torch.zeros(1))
    >>> b = work.buffer("x", (3,), torch.zeros(1))  # the same memory, another shape
    >>> a.data_ptr() == b.data_ptr(), a.is_contiguous()
    (True, True)
    """

    def __init__(self):
        self._local = threading.local()

    def buffer(self, name: str, shape: tuple[int, ...], like: torch.Tensor) -> torch.Tensor:
        key = (name, like.device, like.dtype)
        buffers = self._local.__dict__.setdefault("buffers", {})  # key -> (flat buffer, last shape, its view)
        flat, last, view = buffers.get(key, (None, None, None))
        if last == shape:  # a step of the size before: no op at all
            return view
        n = math.prod(shape)
        with torch.inference_mode(False):  # normal tensors: a step in inference mode may be followed by one outside
            if flat is None or flat.numel() < n:
                flat = torch.empty(n, device=like.device, dtype=like.dtype)
            view = flat[:n].view(shape)
        buffers[key] = (flat, tuple(shape), view)
        return view

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self._local = threading.local()


@dataclasses.dataclass
class EnsembleConfig:
    """Architecture of the ensemble (defaults: MOPO / OfflineRL-Kit / mbrl-lib)."""

    num_members: int = 7
    num_elites: int = 5
    hidden: tuple[int, ...] = (200, 200, 200, 200)
    weight_decay: tuple[float, ...] = (2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4)  # one per layer
    init_max_logvar: float = 0.5
    init_min_logvar: float = -10.0
    logvar_bound_coef: float = 0.01

    def __post_init__(self):
        self.hidden = tuple(self.hidden)
        self.weight_decay = tuple(self.weight_decay)
        if len(self.weight_decay) != len(self.hidden) + 1:
            raise ValueError(f"weight_decay needs one entry per layer ({len(self.hidden) + 1}), "
                             f"got {len(self.weight_decay)}")
        if not 0 < self.num_elites <= self.num_members:
            raise ValueError(f"num_elites must be in 1..num_members={self.num_members}, got {self.num_elites}")


class EnsembleLinear(nn.Module):
    """``E`` independent linear layers applied as one batched matmul.

    Args:
        num_members: ensemble size E.
        in_features: input size.
        out_features: output size.

    Input ``[E, B, in]`` -> output ``[E, B, out]``.
    """

    def __init__(self, num_members: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_members, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(num_members, 1, out_features))
        # truncated-normal init with std 1 / (2 sqrt(in)), as PETS/MBPO
        nn.init.trunc_normal_(self.weight, std=1 / (2 * math.sqrt(in_features)))

    def forward(self, x: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
        """``x @ W + b``, into ``out`` (``[E, B, out]``; without autograd) when given."""
        # bmm then an in-place bias add: faster on CPU than baddbmm, which first copies the broadcast
        # bias into the output (benchmarks/rollout.py; bmm's backward does not need its output)
        return torch.bmm(x, self.weight, out=out).add_(self.bias)


class GaussianEnsemble(nn.Module):
    """A bootstrap ensemble of diagonal-Gaussian MLPs over ``[Δs, r]``.

    Args:
        obs_dim: state size.
        act_dim: action size.
        num_members: E; the other fields of :class:`EnsembleConfig` as keywords.

    Buffers ``input_mean``/``input_std`` standardise ``(s, a)``; they are set by
    :meth:`set_input_stats` (the trainer does it from the training rows).
    ``elites`` holds the indices of the elite members (default: all).
    """

    def __init__(self, obs_dim: int, act_dim: int, num_members: int = 7, **kwargs):
        super().__init__()
        self.config = EnsembleConfig(num_members=num_members, **kwargs)
        cfg = self.config
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.out_dim = obs_dim + 1
        sizes = [obs_dim + act_dim, *cfg.hidden]
        self.layers = nn.ModuleList(EnsembleLinear(num_members, i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.head = EnsembleLinear(num_members, sizes[-1], 2 * self.out_dim)
        self.max_logvar = nn.Parameter(torch.full((1, 1, self.out_dim), cfg.init_max_logvar))
        self.min_logvar = nn.Parameter(torch.full((1, 1, self.out_dim), cfg.init_min_logvar))
        self.register_buffer("input_mean", torch.zeros(obs_dim + act_dim))
        self.register_buffer("input_std", torch.ones(obs_dim + act_dim))
        self.register_buffer("elites", torch.arange(min(cfg.num_elites, num_members)))

    @property
    def num_members(self) -> int:
        return self.config.num_members

    # The S-MDP's encoding of a transition, in one place: inputs (s, a), standardised inside the model
    # (``set_input_stats``); targets [s' − s, r]; ``next_state``/``reward`` invert the targets.

    @staticmethod
    def inputs_targets(rows) -> tuple[torch.Tensor, torch.Tensor]:
        """``x = [s, a]``, ``y = [s' − s, r]`` from TorchRL-layout transitions (``observation``, ``action``,
        ``("next", "observation")``, ``("next", "reward")``)."""
        obs = rows["observation"].float()
        x = torch.cat([obs, rows["action"].float()], dim=-1)
        y = torch.cat([rows["next", "observation"].float() - obs, rows["next", "reward"].float().reshape(-1, 1)],
                      dim=-1)
        return x, y

    @staticmethod
    def next_state(obs: torch.Tensor, prediction: torch.Tensor) -> torch.Tensor:
        """``s' = s + Δs`` from a prediction ``[..., obs_dim + 1]`` of the targets."""
        return obs + prediction[..., :-1]

    @staticmethod
    def reward(prediction: torch.Tensor) -> torch.Tensor:
        """``r`` from a prediction ``[..., obs_dim + 1]`` of the targets."""
        return prediction[..., -1]

    def set_input_stats(self, inputs: torch.Tensor) -> None:
        """Standardisation of ``(s, a)`` from training inputs ``[N, obs_dim + act_dim]``."""
        self.input_mean.copy_(inputs.mean(0))
        self.input_std.copy_(inputs.std(0).clamp_min(1e-6))

    def forward_normalized(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Forward on already-joined inputs ``[E, B, in]`` (raw units); returns mean, bounded logvar."""
        return self._trunk((x - self.input_mean) / self.input_std)

    def _trunk(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.split_output(self._head_output(h))

    def _head_output(self, h: torch.Tensor, out: torch.Tensor | None = None,
                     work: Workspace | None = None) -> torch.Tensor:
        # without autograd the activations are overwritten in place: one [E, B, 200] buffer less per layer
        inplace = not torch.is_grad_enabled()
        for i, layer in enumerate(self.layers):  # a workspace: two buffers in turn, nothing allocated
            buf = None if work is None else work.buffer(f"hidden{i % 2}", (*h.shape[:-1], layer.weight.shape[-1]), h)
            h = F.silu(layer(h, out=buf), inplace=inplace)
        return self.head(h, out=out)

    def split_output(self, out: torch.Tensor, work: Workspace | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, logvar)`` from the head's output ``[..., 2 (obs_dim + 1)]``: the log-variance softly
        bounded by ``max_logvar`` / ``min_logvar``. With ``work`` (no autograd) the log-variance is
        computed in its buffers, the same ops on the same values (the same bits)."""
        mean, logvar = out.chunk(2, dim=-1)
        if work is None:
            logvar = self.max_logvar - F.softplus(self.max_logvar - logvar)
            return mean, self.min_logvar + F.softplus(logvar - self.min_logvar)
        a, b = (work.buffer(name, logvar.shape, logvar) for name in ("logvar0", "logvar1"))
        torch.sub(self.max_logvar, logvar, out=a)
        torch.ops.aten.softplus.out(a, 1, 20, out=b)  # F.softplus's defaults: beta 1, threshold 20
        torch.sub(self.max_logvar, b, out=a)
        torch.sub(a, self.min_logvar, out=b)
        torch.ops.aten.softplus.out(b, 1, 20, out=a)
        return mean, torch.add(self.min_logvar, a, out=b)

    def head_output(self, obs: torch.Tensor, action: torch.Tensor, out: torch.Tensor | None = None,
                    work: Workspace | None = None) -> torch.Tensor:
        """The head's output ``[E, B, 2 (obs_dim + 1)]`` (means, then unbounded log-variances: see
        :meth:`split_output`) for rows ``obs`` ``[B, obs_dim]`` shared by the members (or ``[E, B, obs_dim]``).
        Without autograd it may be written into ``out`` and the activations into ``work``'s buffers."""
        x = torch.cat([obs, action], dim=-1)
        if x.dim() == 2:  # shared rows: standardise once, then view them E times (no copy)
            h = (x - self.input_mean) / self.input_std
            return self._head_output(h.unsqueeze(0).expand(self.num_members, *h.shape), out, work)
        return self._head_output((x - self.input_mean) / self.input_std, out, work)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Predicts ``[Δs, r]`` for every member.

        Args:
            obs: ``[B, obs_dim]`` (shared by all members) or ``[E, B, obs_dim]``.
            action: same leading shape as ``obs``.

        Returns:
            ``(mean, logvar)``, each ``[E, B, obs_dim + 1]``.
        """
        return self.split_output(self.head_output(obs, action))

    def weight_decay_loss(self) -> torch.Tensor:
        """Σ_l decay_l · ||W_l||² / 2 over all members (MOPO's per-layer L2)."""
        mats = [layer.weight for layer in self.layers] + [self.head.weight]
        return sum(d * w.pow(2).sum() / 2 for d, w in zip(self.config.weight_decay, mats))

    def nll_loss(self, x: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Gaussian NLL (+ log-variance bound regulariser + weight decay), and per-member MSE.

        Args:
            x: inputs ``[E, B, in]``; target: ``[E, B, obs_dim + 1]``.

        Returns:
            ``(loss, mse)`` with ``loss`` a scalar summed over members and ``mse`` ``[E]``.
        """
        mean, logvar = self.forward_normalized(x)
        inv_var = torch.exp(-logvar)
        nll = ((mean - target).pow(2) * inv_var + logvar).mean(dim=(1, 2)).sum()
        bounds = self.config.logvar_bound_coef * (self.max_logvar.sum() - self.min_logvar.sum())
        loss = nll + bounds + self.weight_decay_loss()
        mse = (mean - target).detach().pow(2).mean(dim=(1, 2))
        return loss, mse

    @torch.no_grad()
    def mse(self, x: torch.Tensor, target: torch.Tensor, chunk: int = 8192) -> torch.Tensor:
        """Per-member MSE of the means on inputs ``[N, in]`` shared by members; returns ``[E]``."""
        total = torch.zeros(self.num_members, device=x.device)
        for i in range(0, x.shape[0], chunk):
            xb = x[i:i + chunk].unsqueeze(0).expand(self.num_members, -1, -1)
            mean, _ = self.forward_normalized(xb)
            total += (mean - target[i:i + chunk]).pow(2).sum(dim=(1, 2))
        return total / (x.shape[0] * self.out_dim)
