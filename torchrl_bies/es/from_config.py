"""The search of an ``algo`` config: its searcher (:func:`make_searcher`), its iterations
(:func:`search_iterations`) and the S-MDP problem it is evaluated on (:func:`make_problem`)."""
from __future__ import annotations

import dataclasses

from omegaconf import DictConfig, OmegaConf

from torchrl_bies.es.como import ComoCMAES, ComoConfig
from torchrl_bies.es.core import BiES, BiESConfig
from torchrl_bies.es.problem import SMDPProblem
from torchrl_bies.policies import PolicyPopulation

__all__ = ["PARALLEL", "rollout_workers", "OBJECTIVES", "make_searcher", "search_iterations", "make_problem"]


#: ``algo.objective`` -> the evaluation entries BiES is told (bi: BiES; penalized: ES w/p, Eq. 2; lcb: BiES on the
#: members' lower confidence bound of J^r, ``algo.lcb_k``)
OBJECTIVES = {"bi": ("J_r", "J_q"), "penalized": ("J_pen",), "lcb": ("J_r_lcb", "J_q")}


def make_searcher(cfg: DictConfig, theta0, seed: int):
    """The searcher of ``cfg.algo``: BiES (and its ablations) or COMO-CMA-ES."""
    if cfg.searcher == "como_cma_es":
        return ComoCMAES(theta0, ComoConfig(**OmegaConf.to_container(cfg.como, resolve=True), seed=seed))
    if cfg.searcher not in ("bies", "bc"):  # bc: θ₀ itself, never asked (search_iterations is 0)
        raise ValueError(f"unknown searcher {cfg.searcher!r}; valid choices: bies, como_cma_es, bc")

    if cfg.objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {cfg.objective!r}; valid choices: {', '.join(OBJECTIVES)}")
    fields = {f.name for f in dataclasses.fields(BiESConfig)} - {"seed"}
    return BiES(theta0, BiESConfig(**{k: cfg[k] for k in fields}, seed=seed), objectives=OBJECTIVES[cfg.objective])


def search_iterations(cfg: DictConfig) -> int:
    """The ES iterations a run of ``cfg.algo`` makes: ``algo.iterations``, or 0 for ``searcher: bc``."""
    return 0 if cfg.searcher == "bc" else int(cfg.iterations)


#: how a run's rollouts use its threads (the top-level ``parallel``)
PARALLEL = ("blocks", "intra_op")


def rollout_workers(parallel: str, threads: int) -> int:
    """The :class:`SMDPProblem` workers for ``threads`` torch threads: ``intra_op`` (the default) runs the
    population as one block on torch's own intra-op threads, the split inside each op; ``blocks`` splits the
    population over the threads, one torch thread each. Both give the results of one thread, since rows are
    computed in whole tiles (``tests/es/test_problem.py`` checks both); ``intra_op`` ran faster at 2 threads
    on a 2-core AMD EPYC and as fast on an Intel Xeon (``docs/performance.md``).

    >>> rollout_workers("blocks", 2), rollout_workers("intra_op", 2)
    (2, 1)
    """
    if parallel not in PARALLEL:
        raise ValueError(f"unknown parallel {parallel!r}; valid choices: {', '.join(PARALLEL)}")
    return threads if parallel == "blocks" else 1


def make_problem(cfg: DictConfig, env, policy, seed: int = 0, workers: int = 1):
    """The S-MDP evaluation problem of ``cfg.algo`` (``seed``: that of θ's fixed-draw diagnostics; ``workers``:
    the threads its rollouts run on, which change no result)."""
    if (cfg.objective == "lcb") != (cfg.get("lcb_k") is not None):
        raise ValueError(f"algo.objective=lcb and algo.lcb_k go together (got objective={cfg.objective!r}, "
                         f"lcb_k={cfg.get('lcb_k')!r})")
    return SMDPProblem(env, PolicyPopulation(policy), horizon=cfg.horizon, num_starts=cfg.num_starts,
                       q_average=cfg.q_average, penalty_lambda=cfg.penalty_lambda, rollout=cfg.rollout,
                       compile=cfg.compile, crn=cfg.get("crn", "none"), lcb_k=cfg.get("lcb_k"),
                       diag_starts=cfg.get("diag_starts"), diag_seed=seed, workers=workers)
