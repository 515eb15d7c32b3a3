"""BiES as ask/tell (Algorithm 2 of the paper), with its pure pieces exposed.

Per iteration:

1. ``ask()``: ε₁…ε_N ~ N(0, I_d); candidates ``[θ + σε_1 … θ + σε_N, θ − σε_1 … θ − σε_N]``;
2. (the caller evaluates them: J^r, J^q per candidate; see :mod:`torchrl_bies.es.problem`);
3. ``tell(J_r, J_q)``: for each objective separately, rank pairs by
   ``max(J_{k,+}, J_{k,−})``, keep the top b (:func:`elite_indices`) and form its
   gradient (:func:`objective_gradient`):

   - ``grad_normalization="none"`` (Algorithm 2 as printed):
     ``g = 1/(2bσ) Σ_{k∈top b} (J_{k,+} − J_{k,−}) ε_k``;
   - ``"ars"`` (ARS V2-t, Mania et al. 2018, whose elites and normalisation the paper
     uses): ``g = 1/(b σ_R) Σ_{k∈top b} (J_{k,+} − J_{k,−}) ε_k`` with σ_R the standard
     deviation of the 2b elite values of *this* objective, so each g^m is unit-free;
   - ``"l2"``: the ``none`` gradient divided by its norm (both objectives then weigh the
     same in α: α = 0.5 by symmetry for orthogonal directions);

   combine with the MGDA weight ``α = ((g^q − g^r)ᵀ g^q) / ||g^r − g^q||²`` clipped
   to [0, 1] (:func:`mgda_alpha`, Eq. 7) into ``g = α g^r + (1 − α) g^q``, and take
   an ascent step with Adam or plain SGD (``θ ← θ + γ g``, Eq. 5, for which MGDA's
   common-ascent property ``g·g^r = g·g^q = ||g||²`` holds).

A candidate whose objective is ``−inf`` (a diverged S-MDP rollout) ranks worst; in the
gradient it takes the worst finite value of its population. NaN or ``+inf`` is an error.

Each objective's scale (``grad_normalization``) can also be held still, so that ``||g^m||``
carries information instead of being ≈ (4d/b)/(1 + κ_m) at every iteration: ``ars_initial``
divides by the σ_R of the first iteration (θ₀'s population), ``ars_ema`` by a slow moving
average of σ_R (rate ``scale_ema``).

The weight between the objectives (``weighting``):

- ``mgda``: the min-norm weight above (Eq. 7);
- ``constrained``: maximise J^r subject to the disagreement budget ``J^q ≥ J^q_0 − δ|J^q_0|``
  (``δ = constraint_delta``, relative; J^q_0 the population's mean J^q at the first iteration) with a
  Lagrange multiplier λ updated by projected dual ascent on the normalised violation,
  ``λ ← max(0, λ + η (c − Ĵ^q)/|c|)`` (``η = dual_lr``; Ĵ^q the population's mean J^q, c the bound);
  the step is ``g = α g^r + (1 − α) g^q`` with ``α = 1/(1 + λ)``: λ rises while the budget is
  exceeded and falls while there is slack (:func:`dual_ascent`);
- ``constrained_median``: the same with Ĵ^q (and J^q_0) the population's median J^q (``torch.median``: the
  lower of the two middle values of the 2N candidates), which a few outlier rollouts (J^q is heavy-tailed) do not
  move;
- ``cagrad``: the conflict-averse direction of CAGrad (Liu et al., 2021) for two objectives
  (:func:`cagrad_direction`), which maximises the worse objective's improvement within a ball
  of radius ``c||g_0||`` around the average gradient g_0, not pinned to the min-norm point.

Step sizes can decay: ``γ_t = γ · lr_decay^t`` and ``σ_t = σ · sigma_decay^t`` (t the completed
iterations), with Adam or SGD.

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

__all__ = ["BiESConfig", "BiES", "mgda_alpha", "elite_indices", "elite_gradient", "elite_statistics",
           "objective_gradient", "worst_for_nonfinite", "dual_ascent", "cagrad_direction", "GRAD_NORMALIZATIONS",
           "WEIGHTINGS"]

GRAD_NORMALIZATIONS = ("none", "ars", "ars_initial", "ars_ema", "l2")
WEIGHTINGS = ("mgda", "constrained", "constrained_median", "cagrad")


def mgda_alpha(g_r: torch.Tensor, g_q: torch.Tensor) -> torch.Tensor:
    """The min-norm weight ``argmin_{α∈[0,1]} ||α g_r + (1 − α) g_q||`` (Eq. 7).

    Equal gradients (zero denominator) give α = 0.5: every α yields the same g.
    """
    diff = g_r - g_q
    denom = diff.pow(2).sum()
    if denom <= torch.finfo(diff.dtype).tiny:
        return torch.tensor(0.5, dtype=g_r.dtype, device=g_r.device)
    return ((g_q - g_r) @ g_q / denom).clamp(0.0, 1.0)


def dual_ascent(multiplier: float, j_q: float, bound: float, lr: float) -> float:
    """One projected dual-ascent step on the constraint ``J^q ≥ bound``:
    ``max(0, λ + lr · clip((bound − J^q) / |bound|, −1, 1))`` (the violation normalised by the bound, so
    ``lr`` is unit-free; a zero bound uses the raw violation).

    Example:
        >>> dual_ascent(1.0, j_q=-3.0, bound=-2.0, lr=0.5)   # violated: λ rises
        1.25
        >>> dual_ascent(1.0, j_q=-1.0, bound=-2.0, lr=0.5)   # slack: λ falls
        0.75
        >>> dual_ascent(0.1, j_q=-1.0, bound=-2.0, lr=0.5)   # and stays ≥ 0
        0.0
    """
    scale = abs(bound) if bound != 0 else 1.0
    violation = max(-1.0, min(1.0, (bound - j_q) / scale))
    return max(0.0, multiplier + lr * violation)


def cagrad_direction(g_r: torch.Tensor, g_q: torch.Tensor, c: float = 0.5, grid: int = 1001
                     ) -> tuple[torch.Tensor, torch.Tensor]:
    """CAGrad's conflict-averse direction for two objectives (Liu et al., 2021, Alg. 1), written from the
    paper's dual: with ``g_0 = (g_r + g_q)/2`` and ``g_w = w g_r + (1 − w) g_q``, pick
    ``w ∈ [0, 1]`` minimising ``g_wᵀ g_0 + c ||g_0|| ||g_w||`` (on a grid, through the 2 × 2 Gram matrix),
    then ``d = (g_0 + (c ||g_0|| / ||g_w||) g_w) / (1 + c²)``. ``c = 0`` is the average gradient.

    Returns ``(d, α)`` with α the share of g_r in d (``d = s (α g_r + (1 − α) g_q)``, s > 0).

    Example:
        >>> d, a = cagrad_direction(torch.tensor([1.0, 0.0]), torch.tensor([-0.5, 1.0]), c=0.5)
        >>> bool(d @ torch.tensor([1.0, 0.0]) > 0 and d @ torch.tensor([-0.5, 1.0]) > 0), round(float(a), 3)
        (True, 0.538)
    """
    G = torch.stack([g_r, g_q]) @ torch.stack([g_r, g_q]).T  # [[rr, rq], [rq, qq]]
    w = torch.linspace(0, 1, grid, dtype=G.dtype, device=G.device)
    x = torch.stack([w, 1 - w], -1)  # [grid, 2]
    b = torch.tensor([0.5, 0.5], dtype=G.dtype, device=G.device)
    g0_norm = (b @ G @ b).clamp_min(0).sqrt()
    gw_norm = ((x @ G) * x).sum(-1).clamp_min(0).sqrt()
    best = torch.argmin(x @ G @ b + c * g0_norm * gw_norm)
    lam = c * g0_norm / gw_norm[best].clamp_min(1e-12)
    coef = (b + lam * x[best]) / (1 + c ** 2)
    d = coef[0] * g_r + coef[1] * g_q
    return d, coef[0] / coef.sum().clamp_min(1e-12)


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


def elite_statistics(j_plus: torch.Tensor, j_minus: torch.Tensor, top: torch.Tensor) -> dict[str, torch.Tensor]:
    """Signal statistics of one objective over its elite pairs ``top``.

    - ``sigma_R``: standard deviation of the 2b elite values ``{J_{k,+}, J_{k,−}}`` (ARS's σ_R);
    - ``kappa``: ``4 Var(m_k) / mean(Δ_k²)`` with ``m_k`` the pair mean and ``Δ_k = J_{k,+} − J_{k,−}``.
      ``σ_R² = Var(m_k) + mean(Δ_k²)/4``, so with near-orthogonal ε_k the ``ars`` gradient has
      ``||g||² ≈ (4d/b) / (1 + κ)``: κ is how much of the elite spread the antithetic differences
      do not explain (0: all of it is signal). ``inf`` when every Δ_k is 0.

    Example:
        >>> s = elite_statistics(torch.tensor([3., 1.]), torch.tensor([1., 1.]), torch.tensor([0, 1]))
        >>> round(float(s["sigma_R"]), 4), round(float(s["kappa"]), 4)
        (0.866, 0.5)
    """
    jp, jm = j_plus[top], j_minus[top]
    delta, mean = jp - jm, 0.5 * (jp + jm)
    sigma_r = torch.cat([jp, jm]).std(unbiased=False)
    kappa = 4 * mean.var(unbiased=False) / delta.pow(2).mean()
    return {"sigma_R": sigma_r, "kappa": kappa}


def objective_gradient(j_plus: torch.Tensor, j_minus: torch.Tensor, eps: torch.Tensor, num_elites: int,
                       sigma: float, normalization: str = "none", scale: float | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """One objective's ES gradient from its top-b pairs, scaled by ``normalization``.

    ``ars_initial`` / ``ars_ema``: as ``ars`` with ``scale`` (the caller's frozen or averaged σ_R) in place
    of this population's σ_R (``scale=None``: this population's, as ``ars``).

    Returns ``(g, elite indices, stats)`` with ``stats``: ``raw_norm`` (norm of the ``none``
    gradient), ``sigma_R`` and ``kappa`` (:func:`elite_statistics`).

    ``ars``: ``g = 1/(b σ_R) Σ_top Δ_k ε_k`` (ARS V2-t); σ_R = 0 (every elite value equal, so every
    Δ_k = 0) gives g = 0.

    Example:
        >>> eps = torch.eye(2)
        >>> g, top, _ = objective_gradient(torch.tensor([3., 1.]), torch.tensor([1., 1.]), eps, 2, 0.5, "ars")
        >>> [round(x, 4) for x in g.tolist()]  # Δ = (2, 0), σ_R = √0.75
        [1.1547, 0.0]
    """
    if normalization not in GRAD_NORMALIZATIONS:
        raise ValueError(f"unknown grad_normalization {normalization!r}; valid choices: "
                         f"{', '.join(GRAD_NORMALIZATIONS)}")
    g, top = elite_gradient(j_plus, j_minus, eps, num_elites, sigma)
    stats = elite_statistics(j_plus, j_minus, top)
    stats["raw_norm"] = g.norm()
    if normalization in ("ars", "ars_initial", "ars_ema"):  # Σ Δ ε / (b s) = g · 2σ / s, the same sum rescaled
        sigma_r = stats["sigma_R"] if scale is None else torch.as_tensor(scale, dtype=g.dtype, device=g.device)
        g = g * (2 * sigma / sigma_r) if sigma_r > torch.finfo(sigma_r.dtype).tiny else torch.zeros_like(g)
    elif normalization == "l2" and stats["raw_norm"] > 0:
        g = g / stats["raw_norm"]
    return g, top, stats


def worst_for_nonfinite(j: torch.Tensor, name: str = "J") -> tuple[torch.Tensor, int]:
    """``j`` with every ``−inf`` (a diverged candidate) replaced by the worst finite value, so it ranks
    last and its antithetic difference stays finite; returns ``(j, number replaced)``.

    Raises:
        ValueError: on NaN or ``+inf`` (never a valid objective), or when no value is finite.

    Example:
        >>> worst_for_nonfinite(torch.tensor([1.0, -float("inf"), 3.0]))
        (tensor([1., 1., 3.]), 1)
    """
    if torch.isnan(j).any() or torch.isposinf(j).any():
        raise ValueError(f"{name} holds NaN or +inf: a candidate's objective must be finite, or -inf when its "
                         f"rollout diverged")
    bad = torch.isneginf(j)
    n_bad = int(bad.sum())
    if n_bad == 0:
        return j, 0
    if n_bad == j.numel():
        raise ValueError(f"every candidate's {name} is -inf: every S-MDP rollout of the population diverged")
    return torch.where(bad, j[~bad].min(), j), n_bad


@dataclasses.dataclass
class BiESConfig:
    """BiES hyperparameters (one set for all tasks; see torchrl_bies/conf/algo/bies.yaml)."""

    num_pairs: int = 32  # N antithetic pairs -> 2N candidates
    num_elites: int = 16  # b, per objective
    sigma: float = 0.02  # perturbation scale
    lr: float = 0.005  # γ
    optimizer: str = "adam"  # adam | sgd
    alpha: float | None = None  # None: MGDA (Eq. 7); a number: fixed weight on J^r
    grad_normalization: str = "none"  # none (Algorithm 2 as printed) | ars (÷ b σ_R, ARS V2-t) | ars_initial
    #                                   (÷ b σ_R of iteration 1) | ars_ema (÷ b · moving average of σ_R) | l2
    scale_ema: float = 0.05  # rate of ars_ema's moving average
    weighting: str = "mgda"  # mgda (Eq. 7) | constrained (J^r s.t. a disagreement budget) | constrained_median
    #                          (its population statistic the median) | cagrad
    constraint_delta: float = 1.0  # constrained: J^q ≥ J^q_0 − δ|J^q_0| (δ = 1: the disagreement may double)
    dual_lr: float = 0.5  # constrained: η of the multiplier's dual ascent
    multiplier_init: float = 1.0  # constrained: λ_0 (α_0 = 1/(1 + λ_0))
    cagrad_c: float = 0.5  # cagrad: radius c
    lr_decay: float = 1.0  # γ_t = γ · lr_decay^t
    sigma_decay: float = 1.0  # σ_t = σ · sigma_decay^t
    seed: int = 0

    def __post_init__(self):
        if not 0 < self.num_elites <= self.num_pairs:
            raise ValueError(f"num_elites must be in 1..num_pairs={self.num_pairs}, got {self.num_elites}")
        if self.optimizer not in ("adam", "sgd"):
            raise ValueError(f"unknown optimizer {self.optimizer!r}; valid choices: adam, sgd")
        if self.grad_normalization not in GRAD_NORMALIZATIONS:
            raise ValueError(f"unknown grad_normalization {self.grad_normalization!r}; valid choices: "
                             f"{', '.join(GRAD_NORMALIZATIONS)}")
        if not self.sigma > 0:
            raise ValueError(f"sigma must be > 0, got {self.sigma}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if self.alpha is not None and not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1] or null, got {self.alpha}")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"unknown weighting {self.weighting!r}; valid choices: {', '.join(WEIGHTINGS)}")
        for name in ("lr_decay", "sigma_decay", "scale_ema"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        for name in ("constraint_delta", "dual_lr", "multiplier_init", "cagrad_c"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


class BiES:
    """The bi-objective ES searcher over a flat parameter vector θ.

    Args:
        theta0: initial parameters ``[d]`` (e.g. the behaviour-cloned policy's).
        cfg: hyperparameters.
        objectives: the evaluation entries :meth:`tell` takes (a :class:`~torchrl_bies.es.searcher.Searcher`):
            ``("J_r", "J_q")`` for BiES, ``("J_pen",)`` for single-objective ES w/p.
    """

    def __init__(self, theta0: torch.Tensor, cfg: BiESConfig | None = None,
                 objectives: tuple[str, ...] = ("J_r", "J_q")):
        if not 1 <= len(objectives) <= 2:
            raise ValueError(f"BiES takes one or two objectives, got {objectives!r}")
        self.objectives = tuple(objectives)
        self.cfg = cfg or BiESConfig()
        self._theta = torch.nn.Parameter(theta0.detach().clone().float())
        if self.cfg.optimizer == "adam":
            self.opt = torch.optim.Adam([self._theta], lr=self.cfg.lr)
        else:
            self.opt = torch.optim.SGD([self._theta], lr=self.cfg.lr)
        self.generator = torch.Generator(device=self._theta.device).manual_seed(self.cfg.seed)
        self.iteration = 0
        self._eps: torch.Tensor | None = None
        self.scales: dict[str, float] = {}  # ars_initial / ars_ema: each objective's σ_R scale
        self.multiplier = float(self.cfg.multiplier_init)  # constrained: λ
        self.q_reference: float | None = None  # constrained: J^q_0

    @property
    def sigma(self) -> float:
        """σ_t, the perturbation scale of the next :meth:`ask`."""
        return self.cfg.sigma * self.cfg.sigma_decay ** self.iteration

    @property
    def lr(self) -> float:
        """γ_t, the step size of the next :meth:`tell`."""
        return self.cfg.lr * self.cfg.lr_decay ** self.iteration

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
        step = self.sigma * self._eps
        return torch.cat([self.theta + step, self.theta - step])

    def _objective_gradient(self, j: torch.Tensor, name: str):
        n, norm = self.cfg.num_pairs, self.cfg.grad_normalization
        scale = None
        if norm in ("ars_initial", "ars_ema"):  # this population's σ_R enters only through the kept scale
            top = elite_indices(j[:n], j[n:], self.cfg.num_elites)
            sigma_r = float(elite_statistics(j[:n], j[n:], top)["sigma_R"])
            kept = self.scales.get(name, 0.0)
            if not kept > 0:  # the first iteration (or every value equal so far): this one's
                kept = sigma_r
            elif norm == "ars_ema":
                kept = (1 - self.cfg.scale_ema) * kept + self.cfg.scale_ema * sigma_r
            self.scales[name] = kept
            scale = kept
        return objective_gradient(j[:n], j[n:], self._eps, self.cfg.num_elites, self.sigma, norm, scale)

    def _weight(self, g_r: torch.Tensor, g_q: torch.Tensor, j_q: torch.Tensor, info: dict):
        """The combined direction and α under :attr:`cfg.weighting` (a fixed ``alpha`` overrides it)."""
        cfg = self.cfg
        if cfg.alpha is not None:
            alpha = torch.tensor(cfg.alpha)
        elif cfg.weighting == "mgda":
            alpha = mgda_alpha(g_r, g_q)
        elif cfg.weighting in ("constrained", "constrained_median"):
            # the population's mean (or median) J^q: 2N candidates around θ, each averaged over its M starts
            j_hat = float(j_q.mean() if cfg.weighting == "constrained" else j_q.median())
            if self.q_reference is None:
                self.q_reference = j_hat
            bound = self.q_reference - cfg.constraint_delta * abs(self.q_reference)
            self.multiplier = dual_ascent(self.multiplier, j_hat, bound, cfg.dual_lr)
            alpha = torch.tensor(1.0 / (1.0 + self.multiplier))
            info.update(multiplier=self.multiplier, J_q_bound=bound)
        else:
            g, alpha = cagrad_direction(g_r, g_q, cfg.cagrad_c)
            return g, alpha
        return alpha * g_r + (1 - alpha) * g_q, alpha

    def _checked(self, j: torch.Tensor, name: str) -> tuple[torch.Tensor, int]:
        try:
            return worst_for_nonfinite(j.to(self._theta.device, torch.float32), name)
        except ValueError as err:
            raise ValueError(f"iteration {self.iteration + 1}: {err}") from None

    def front(self) -> None:
        """BiES follows one point: no front."""
        return None

    def tell(self, j_r: torch.Tensor, j_q: torch.Tensor | None = None) -> dict:
        """Updates θ from the candidates' objectives (order of :meth:`ask`); returns iteration statistics.

        ``−inf`` marks a diverged candidate (worst rank); NaN or ``+inf`` raise ``ValueError``.
        """
        if self._eps is None:
            raise RuntimeError("tell() before ask()")
        j_r, diverged_r = self._checked(j_r, self.objectives[0])
        g_r, top_r, st_r = self._objective_gradient(j_r, "r")
        first = self.objectives[0]  # "J_r" for BiES, "J_pen" for ES w/p: columns named for what they hold
        info = {"iteration": self.iteration, f"{first}_mean": float(j_r.mean()), f"{first}_max": float(j_r.max()),
                "grad_r_norm": float(st_r["raw_norm"]), "g_r_norm": float(g_r.norm()),
                "sigma_R_r": float(st_r["sigma_R"]), "kappa_r": float(st_r["kappa"]), "diverged": diverged_r,
                "elites_r": top_r.tolist()}
        if j_q is None:
            g, alpha = g_r, torch.tensor(1.0)
        else:
            j_q, diverged_q = self._checked(j_q, self.objectives[1] if len(self.objectives) > 1 else "J_q")
            g_q, top_q, st_q = self._objective_gradient(j_q, "q")
            g, alpha = self._weight(g_r, g_q, j_q, info)
            cos = (g_r @ g_q / (g_r.norm() * g_q.norm()).clamp_min(1e-12))
            info.update(J_q_mean=float(j_q.mean()), J_q_max=float(j_q.max()), grad_q_norm=float(st_q["raw_norm"]),
                        g_q_norm=float(g_q.norm()), sigma_R_q=float(st_q["sigma_R"]), kappa_q=float(st_q["kappa"]),
                        grad_cos=float(cos), elites_q=top_q.tolist(), diverged=max(diverged_r, diverged_q))
        if not torch.isfinite(g).all():
            raise FloatingPointError(f"non-finite search direction at iteration {self.iteration + 1}")
        before = self.theta.clone()
        info.update(lr=self.lr, sigma=self.sigma, **{f"scale_{k}": v for k, v in self.scales.items()})
        for group in self.opt.param_groups:
            group["lr"] = self.lr
        self.opt.zero_grad(set_to_none=True)
        self._theta.grad = -g  # ascent
        self.opt.step()
        if not torch.isfinite(self._theta).all():
            raise FloatingPointError(f"θ became non-finite at iteration {self.iteration + 1}")
        self.iteration += 1
        self._eps = None
        # ||θ_{t+1} − θ_t||: what the optimiser made of g (SGD: lr·||g||; Adam: at most about lr·√d, exactly that
        # on the first step, whatever g's scale, and less where g's signs flip between iterations)
        info.update(alpha=float(alpha), grad_norm=float(g.norm()),
                    step_norm=float((self.theta - before).norm()))
        return info

    def state_dict(self) -> dict:
        return {"theta": self.theta.clone(), "optimizer": self.opt.state_dict(), "iteration": self.iteration,
                "generator": self.generator.get_state(), "scales": dict(self.scales),
                "multiplier": self.multiplier, "q_reference": self.q_reference}

    def load_state_dict(self, state: dict) -> None:
        with torch.no_grad():
            self._theta.copy_(state["theta"])
        self.opt.load_state_dict(state["optimizer"])
        self.iteration = int(state["iteration"])
        self.generator.set_state(state["generator"])
        # checkpoints written before these fields existed hold the defaults' state
        self.scales = dict(state.get("scales", {}))
        self.multiplier = float(state.get("multiplier", self.cfg.multiplier_init))
        self.q_reference = state.get("q_reference")
