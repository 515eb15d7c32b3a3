"""The searcher interface the ES loop drives: BiES (and ES w/p), COMO-CMA-ES, and yours.

A searcher proposes candidate parameter vectors (``ask``), is told the objectives the
S-MDP gave them (``tell``), and exposes its current policy ``theta``. It names the
evaluation entries it reads in ``objectives`` (keys of
:meth:`~torchrl_bies.es.problem.SMDPProblem.evaluate`), so the loop passes
``tell(*[out[k] for k in searcher.objectives])`` and never branches on the searcher's type.

Adding a searcher (e.g. plain random search on J^r) is a class with these members:

    >>> import torch
    >>> class RandomSearch:
    ...     objectives = ("J_r",)
    ...     def __init__(self, theta0, sigma=0.02, seed=0):
    ...         self.theta, self.sigma, self.iteration = theta0.clone(), sigma, 0
    ...         self.population_size, self.g = 8, torch.Generator().manual_seed(seed)
    ...     def ask(self):
    ...         self._x = self.theta + self.sigma * torch.randn(8, self.theta.numel(), generator=self.g)
    ...         return self._x
    ...     def tell(self, j_r):
    ...         self.theta, self.iteration = self._x[j_r.argmax()], self.iteration + 1
    ...         return {"iteration": self.iteration - 1, "J_r_max": float(j_r.max())}
    ...     def front(self):
    ...         return None
    ...     def state_dict(self):
    ...         return {"theta": self.theta, "iteration": self.iteration, "g": self.g.get_state()}
    ...     def load_state_dict(self, s):
    ...         self.theta, self.iteration = s["theta"], s["iteration"]; self.g.set_state(s["g"])
    >>> isinstance(RandomSearch(torch.zeros(3)), Searcher)
    True
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

__all__ = ["Searcher"]


@runtime_checkable
class Searcher(Protocol):
    """What :class:`~torchrl_bies.trainers.loop.ESLoop` needs from a search algorithm."""

    #: the evaluation entries ``tell`` takes, in order (``("J_r", "J_q")``, ``("J_pen",)``, ...)
    objectives: tuple[str, ...]
    #: completed iterations
    iteration: int

    @property
    def theta(self) -> torch.Tensor:
        """The policy the searcher would deploy now, ``[d]``."""

    @property
    def population_size(self) -> int:
        """Candidates per :meth:`ask`."""

    def ask(self) -> torch.Tensor:
        """The next candidates, ``[P, d]`` (P even: the problem evaluates antithetic pairs)."""

    def tell(self, *objectives: torch.Tensor) -> dict:
        """Updates from the candidates' objectives (``objectives`` order); returns iteration statistics
        (``alpha``, ``J_r_mean``, ... whatever it has: the loop logs what it gets)."""

    def front(self) -> dict | None:
        """The current non-dominated set (``theta``, ``J_r``, ``J_q``), or ``None`` for single-point searchers."""

    def state_dict(self) -> dict:
        """Everything needed to resume exactly (tensors, numbers, strings, lists: ``weights_only``-loadable)."""

    def load_state_dict(self, state: dict) -> None:
        """Restores :meth:`state_dict`."""
