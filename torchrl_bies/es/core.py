"""BiES as ask/tell (Algorithm 2 of the paper), with its pure pieces exposed.

Per iteration:

1. ``ask()``: ε₁…ε_N ~ N(0, I_d); candidates ``[θ + σε_1 … θ + σε_N, θ − σε_1 … θ − σε_N]``;
2. (the caller evaluates them: J^r, J^q per candidate; see :mod:`torchrl_bies.es.problem`);
3. ``tell(J_r, J_q)``: for each objective separately, rank pairs by
   ``max(J_{k,+}, J_{k,−})``, keep the top b (:func:`elite_indices`) and form
   ``g = 1/(2bσ) Σ_{k∈top b} (J_{k,+} − J_{k,−}) ε_k`` (:func:`elite_gradient`);
   combine with the MGDA weight ``α = ((g^q − g^r)ᵀ g^q) / ||g^r − g^q||²`` clipped
   to [0, 1] (:func:`mgda_alpha`, Eq. 7) into ``g = α g^r + (1 − α) g^q``, and take
   an ascent step with Adam (or SGD).

``alpha`` fixed in the config gives the ``bies_fixed_alpha`` ablation; passing
``J_q=None`` gives single-objective ES (``es_wp`` passes J = Σ(r̂ − λu) as J_r).

Example (a sphere, maximising −||θ − 1||²):
    >>> import torch
    >>> es = BiES(torch.zeros(5), BiESConfig(num_pairs=20, num_elites=10, sigma=0.1, lr=0.1, seed=0))
    >>> for _ in range(100):
    ...     x = es.ask()
    ...     _ = es.tell(-(x - 1).pow(2).sum(-1), None)
    >>> bool((es.theta - 1).abs().max() < 0.2)
    True
"""
from __future__ import annotations

import dataclasses

import torch

__all__ = ["BiESConfig", "BiES", "mgda_alpha", "elite_indices", "elite_gradient"]


def mgda_alpha(g_r: torch.Tensor, g_q: torch.Tensor) -> torch.Tensor:
    """The min-norm weight ``argmin_{α∈[0,1]} ||α g_r + (1 − α) g_q||`` (Eq. 7).

    Equal gradients (zero denominator) give α = 0.5: every α yields the same g.
    """
    diff = g_r - g_q
    denom = diff.pow(2).sum()
    if denom <= torch.finfo(diff.dtype).tiny:
        return torch.tensor(0.5, dtype=g_r.dtype, device=g_r.device)
    return ((g_q - g_r) @ g_q / denom).clamp(0.0, 1.0)


def elite_indices(j_plus: torch.Tensor, j_minus: torch.Tensor, num_elites: int) -> torch.Tensor:
    """Indices of the top-b pairs ranked by ``max(J_+, J_−)`` (best first)."""
    score = torch.maximum(j_plus, j_minus)
    return torch.topk(score, num_elites, sorted=True).indices


def elite_gradient(j_plus: torch.Tensor, j_minus: torch.Tensor, eps: torch.Tensor, num_elites: int,
                   sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``g = 1/(2bσ) Σ_{k∈top b} (J_{k,+} − J_{k,−}) ε_k``; returns ``(g, elite indices)``."""
    top = elite_indices(j_plus, j_minus, num_elites)
    g = (j_plus[top] - j_minus[top]) @ eps[top] / (2 * num_elites * sigma)
    return g, top


@dataclasses.dataclass
class BiESConfig:
    """BiES hyperparameters (one set for all tasks; see conf/algo/bies.yaml)."""

    num_pairs: int = 32  # N antithetic pairs -> 2N candidates
    num_elites: int = 16  # b, per objective
    sigma: float = 0.02  # perturbation scale
    lr: float = 0.005  # γ
    optimizer: str = "adam"  # adam | sgd
    alpha: float | None = None  # None: MGDA (Eq. 7); a number: fixed weight on J^r
    grad_normalization: str = "none"  # none (paper) | l2: each g^m / ||g^m|| before α
    seed: int = 0

    def __post_init__(self):
        if not 0 < self.num_elites <= self.num_pairs:
            raise ValueError(f"num_elites must be in 1..num_pairs={self.num_pairs}, got {self.num_elites}")
        if self.optimizer not in ("adam", "sgd"):
            raise ValueError(f"unknown optimizer {self.optimizer!r}; valid choices: adam, sgd")
        if self.grad_normalization not in ("none", "l2"):
            raise ValueError(f"unknown grad_normalization {self.grad_normalization!r}; valid choices: none, l2")
        if self.alpha is not None and not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1] or null, got {self.alpha}")


class BiES:
    """The bi-objective ES searcher over a flat parameter vector θ.

    Args:
        theta0: initial parameters ``[d]`` (e.g. the behaviour-cloned policy's).
        cfg: hyperparameters.
    """

    def __init__(self, theta0: torch.Tensor, cfg: BiESConfig | None = None):
        self.cfg = cfg or BiESConfig()
        self._theta = torch.nn.Parameter(theta0.detach().clone().float())
        if self.cfg.optimizer == "adam":
            self.opt = torch.optim.Adam([self._theta], lr=self.cfg.lr)
        else:
            self.opt = torch.optim.SGD([self._theta], lr=self.cfg.lr)
        self.generator = torch.Generator(device=self._theta.device).manual_seed(self.cfg.seed)
        self.iteration = 0
        self._eps: torch.Tensor | None = None

    @property
    def theta(self) -> torch.Tensor:
        return self._theta.detach()

    @property
    def population_size(self) -> int:
        """Candidates per :meth:`ask` (2N)."""
        return 2 * self.cfg.num_pairs

    def ask(self) -> torch.Tensor:
        """The 2N candidates ``[θ + σε; θ − σε]``, ``[2N, d]``."""
        d = self._theta.numel()
        self._eps = torch.randn(self.cfg.num_pairs, d, generator=self.generator, device=self._theta.device)
        step = self.cfg.sigma * self._eps
        return torch.cat([self.theta + step, self.theta - step])

    def _objective_gradient(self, j: torch.Tensor):
        n = self.cfg.num_pairs
        g, top = elite_gradient(j[:n], j[n:], self._eps, self.cfg.num_elites, self.cfg.sigma)
        norm = g.norm()
        if self.cfg.grad_normalization == "l2" and norm > 0:
            g = g / norm
        return g, top, norm

    def tell(self, j_r: torch.Tensor, j_q: torch.Tensor | None) -> dict:
        """Updates θ from the candidates' objectives (order of :meth:`ask`); returns iteration statistics."""
        if self._eps is None:
            raise RuntimeError("tell() before ask()")
        j_r = j_r.to(self._theta.device, torch.float32)
        if not torch.isfinite(j_r).all() or (j_q is not None and not torch.isfinite(j_q).all()):
            raise ValueError("non-finite objective values passed to tell()")
        g_r, top_r, norm_r = self._objective_gradient(j_r)
        info = {"iteration": self.iteration, "J_r_mean": float(j_r.mean()), "J_r_max": float(j_r.max()),
                "grad_r_norm": float(norm_r), "elites_r": top_r.tolist()}
        if j_q is None:
            g, alpha = g_r, torch.tensor(1.0)
        else:
            j_q = j_q.to(self._theta.device, torch.float32)
            g_q, top_q, norm_q = self._objective_gradient(j_q)
            alpha = torch.tensor(self.cfg.alpha) if self.cfg.alpha is not None else mgda_alpha(g_r, g_q)
            g = alpha * g_r + (1 - alpha) * g_q
            cos = (g_r @ g_q / (g_r.norm() * g_q.norm()).clamp_min(1e-12))
            info.update(J_q_mean=float(j_q.mean()), J_q_max=float(j_q.max()), grad_q_norm=float(norm_q),
                        grad_cos=float(cos), elites_q=top_q.tolist())
        self.opt.zero_grad(set_to_none=True)
        self._theta.grad = -g  # ascent
        self.opt.step()
        self.iteration += 1
        self._eps = None
        info.update(alpha=float(alpha), grad_norm=float(g.norm()))
        return info

    def state_dict(self) -> dict:
        return {"theta": self.theta.clone(), "optimizer": self.opt.state_dict(), "iteration": self.iteration,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self._theta.copy_(state["theta"])
        self.opt.load_state_dict(state["optimizer"])
        self.iteration = int(state["iteration"])
        self.generator.set_state(state["generator"])
