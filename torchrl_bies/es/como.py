"""COMO-CMA-ES (PyPI ``comocma``: Sofomore over CMA-ES kernels) on BiES's two objectives.

The same ask/tell surface as :class:`~torchrl_bies.es.core.BiES`, so the same
problem, loop, trainer hook and evaluation run it: ``ask()`` returns every
kernel's offspring (padded to an even count: the problem evaluates pairs with
shared start states; Sofomore re-evaluates each kernel's incumbent with its
offspring), ``tell(J_r, J_q)`` passes ``(−J^r, −J^q)`` (both
minimised) to Sofomore. Kernels are separable (diagonal) CMA-ES when
``diagonal`` — full covariance is impractical for policies with thousands of
parameters.

Deployed policy (``theta``), chosen from the kernels' incumbents on the
current front (``pareto_set_cut``, all incumbents if it is empty) by ``select``:

- ``knee`` (default): the point closest to the ideal point after scaling each
  objective to [0, 1] over the front — a balanced return/uncertainty trade-off;
- ``max_return``: the highest J^r;
- ``max_certainty``: the highest J^q.

The reference point (needed for the hypervolume) is set from the first
population: per objective, its worst value plus ``reference_margin`` times
the population's range.

Example:
    >>> import torch
    >>> es = ComoCMAES(torch.zeros(4), ComoConfig(num_kernels=3, sigma0=0.3, seed=1))
    >>> for _ in range(5):
    ...     x = es.ask()
    ...     _ = es.tell(-(x - 1).pow(2).sum(-1), -(x + 1).pow(2).sum(-1))
    >>> es.front()["J_r"].shape[0] >= 1
    True
"""
from __future__ import annotations

import contextlib
import dataclasses

import numpy as np
import torch

from torchrl_bies.es.core import worst_for_nonfinite

__all__ = ["ComoConfig", "ComoCMAES", "SELECTION_RULES"]

SELECTION_RULES = ("knee", "max_return", "max_certainty")


@dataclasses.dataclass
class ComoConfig:
    num_kernels: int = 5
    sigma0: float = 0.02
    popsize: int | None = None  # per kernel; None: CMA-ES's default 4 + 3 ln d
    diagonal: bool = True
    select: str = "knee"
    reference_margin: float = 0.1
    seed: int = 0

    def __post_init__(self):
        if self.select not in SELECTION_RULES:
            raise ValueError(f"unknown select rule {self.select!r}; valid choices: {', '.join(SELECTION_RULES)}")


class ComoCMAES:
    """Multi-objective CMA-ES over a flat parameter vector (a :class:`~torchrl_bies.es.searcher.Searcher`)."""

    objectives = ("J_r", "J_q")

    def __init__(self, theta0: torch.Tensor, cfg: ComoConfig | None = None):
        self.cfg = cfg or ComoConfig()
        self.device = theta0.device
        self._theta0 = theta0.detach().clone()
        self._build()

    def _build(self) -> None:
        """A fresh Sofomore at θ₀ with the seeded random streams (the state before the first ask)."""
        import comocma

        x0 = self._theta0.cpu().double().numpy()
        # the kernels sample from one RandomState of this searcher; what cma and Sofomore draw from
        # NumPy's global generator comes from a second stream of ours, swapped in around every call
        kernel_seq, global_seq = np.random.SeedSequence(self.cfg.seed).spawn(2)
        self._kernel_rng = np.random.RandomState(kernel_seq.generate_state(4))
        opts = {"verbose": -9, "CMA_diagonal": self.cfg.diagonal, "randn": self._kernel_rng.randn}
        if self.cfg.popsize is not None:
            opts["popsize"] = self.cfg.popsize
        self._np_state = np.random.RandomState(global_seq.generate_state(4)).get_state()
        with self._own_rng():
            self.moes = comocma.Sofomore(comocma.get_cmas(self.cfg.num_kernels * [x0], self.cfg.sigma0, opts),
                                         reference_point=None, opts={"verb_log": 0, "verb_disp": 0})
        self.iteration = 0
        self._asked = None
        self._told: list[np.ndarray] = []  # every tell's objective values: the checkpoint replays them

    @property
    def population_size(self) -> int:
        """Candidates per :meth:`ask`: every kernel's incumbent and offspring, padded to even."""
        n = sum(k.popsize + 1 for k in self.moes.kernels)
        return n + n % 2

    @contextlib.contextmanager
    def _own_rng(self):
        outer = np.random.get_state()
        np.random.set_state(self._np_state)
        try:
            yield
        finally:
            self._np_state = np.random.get_state()
            np.random.set_state(outer)

    def ask(self) -> torch.Tensor:
        with self._own_rng():
            self._asked = self.moes.ask("all")
        x = torch.as_tensor(np.asarray(self._asked), dtype=torch.float32, device=self.device)
        if x.shape[0] % 2:  # the problem evaluates pairs: pad with a copy, ignored by tell()
            x = torch.cat([x, x[-1:]])
        return x

    def tell(self, j_r: torch.Tensor, j_q: torch.Tensor) -> dict:
        if self._asked is None:
            raise RuntimeError("tell() before ask()")
        n = len(self._asked)
        # a diverged candidate (-inf) gets the worst finite value: dominated, and CMA's ranks stay finite
        j_r, _ = worst_for_nonfinite(j_r[:n], "J_r")
        j_q, _ = worst_for_nonfinite(j_q[:n], "J_q")
        self._tell_values(-torch.stack([j_r, j_q], -1).double().cpu().numpy())
        front = self.front()
        return {"iteration": self.iteration - 1, "J_r_mean": float(j_r[:n].mean()), "J_r_max": float(j_r[:n].max()),
                "J_q_mean": float(j_q[:n].mean()), "J_q_max": float(j_q[:n].max()), "alpha": float("nan"),
                "front_size": int(front["J_r"].shape[0]), "hypervolume": float(self.moes.best_hypervolume_pareto_front)}

    def _tell_values(self, f: np.ndarray) -> None:
        """Tells the asked candidates their minimised objectives ``f = [−J^r, −J^q]``."""
        if self.moes.reference_point is None:
            span = f.max(0) - f.min(0)
            self.moes.reference_point = (f.max(0) + self.cfg.reference_margin * np.maximum(span, 1e-8)).tolist()
        with self._own_rng():
            self.moes.tell(self._asked, f.tolist())
        self._told.append(f)
        self._asked = None
        self.iteration += 1

    def front(self) -> dict[str, torch.Tensor]:
        """The kernels' non-dominated incumbents: ``theta [F, d]``, ``J_r [F]``, ``J_q [F]``.

        As in Sofomore, the objective values are those of each incumbent when it was last evaluated
        (the kernel means move after every tell).
        """
        if self.iteration == 0:  # nothing told yet: the start point
            return {"theta": self._theta0.unsqueeze(0), "J_r": torch.zeros(1), "J_q": torch.zeros(1)}
        xs, fs = self.moes.pareto_set_cut, self.moes.pareto_front_cut
        if not len(xs):
            xs = [k.incumbent for k in self.moes.kernels]
            fs = [k.objective_values for k in self.moes.kernels]
        f = torch.as_tensor(np.asarray(fs, dtype=np.float64))
        return {"theta": torch.as_tensor(np.asarray(xs), dtype=torch.float32, device=self.device),
                "J_r": -f[:, 0], "J_q": -f[:, 1]}

    @property
    def theta(self) -> torch.Tensor:
        """The deployed policy's parameters, chosen from the front by ``cfg.select``."""
        front = self.front()
        if self.cfg.select == "max_return":
            k = int(front["J_r"].argmax())
        elif self.cfg.select == "max_certainty":
            k = int(front["J_q"].argmax())
        else:
            obj = torch.stack([front["J_r"], front["J_q"]], -1)
            span = (obj.max(0).values - obj.min(0).values).clamp_min(1e-12)
            scaled = (obj.max(0).values - obj) / span  # 0 at the best value of each objective
            k = int(scaled.norm(dim=-1).argmin())
        return front["theta"][k]

    def state_dict(self) -> dict:
        """The objective values told so far (``[iterations, candidates, 2]``, float64). Sofomore's own
        objects cannot be saved without pickle, so :meth:`load_state_dict` rebuilds them by replaying
        every ask/tell from the seeded start: the same candidates, the same state, no code in the file."""
        told = torch.as_tensor(np.stack(self._told)) if self._told else torch.zeros(0, 0, 2, dtype=torch.float64)
        return {"iteration": self.iteration, "told": told}

    def load_state_dict(self, state: dict) -> None:
        self._build()
        for f in state["told"].numpy():
            with self._own_rng():
                self._asked = self.moes.ask("all")
            self._tell_values(f)
        if self.iteration != int(state["iteration"]):
            raise ValueError(f"COMO-CMA-ES state says {state['iteration']} iterations but holds {self.iteration}")
