"""Every random stream of a run, from its one seed, in one place: :func:`run_seeds`.

Streams that must differ between a run's parts (the ES perturbations, the S-MDP's
transition noise, the policy's initial weights) are split from the run seed with
NumPy's ``SeedSequence`` (:func:`derive_seeds`): two ``torch.Generator`` seeded
alike would produce the same numbers. Three streams are shared on purpose by every
method run with the same seed, and keep the run seed (or a fixed offset of it):
the S-MDP's training (one cached S-MDP per dataset and seed), behaviour cloning
(one BC start per seed) and the real-environment evaluation episodes.

Example:
    >>> a, b = derive_seeds(0, "searcher", "smdp")
    >>> a != b and derive_seeds(0, "searcher")[0] == a
    True
    >>> s = run_seeds(3)
    >>> (s.model, s.bc, s.eval, s.searcher == derive_seeds(3, "searcher")[0])
    (3, 3, 10003, True)
"""
from __future__ import annotations

import dataclasses
import zlib

import numpy as np

__all__ = ["EVAL_SEED_OFFSET", "RunSeeds", "derive_seeds", "run_seeds"]

#: real-env evaluation episode ``i`` of a run with seed ``k`` is reset with ``EVAL_SEED_OFFSET + k + i``: the same
#: episodes for every method of a seed, away from the first reset seeds of dataset generation (a large random
#: dataset resets enough episodes to reach 10 000 too; one start state in common is harmless)
EVAL_SEED_OFFSET = 10_000


@dataclasses.dataclass(frozen=True)
class RunSeeds:
    """The seeds of one run's random streams (see the module docstring for why each is what it is)."""

    run: int  # torch's global RNG at the start (anything not listed below)
    model: int  # the S-MDP's training: split, bootstrap, minibatches (shared by every method: one cached S-MDP)
    bc: int  # behaviour cloning's holdout and minibatches (shared: one BC start per seed)
    eval: int  # the first real-env evaluation episode's reset seed (shared: the same episodes for every method)
    searcher: int  # the searcher's perturbations (BiES) or sampling (COMO-CMA-ES)
    smdp: int  # the S-MDP env's transition noise and start states
    policy: int  # the policy's initial weights (θ₀ without BC; BC starts from them)


def run_seeds(seed: int) -> RunSeeds:
    """Every stream of a run with seed ``seed``."""
    searcher, smdp, policy = derive_seeds(seed, "searcher", "smdp", "policy")
    return RunSeeds(run=int(seed), model=int(seed), bc=int(seed), eval=EVAL_SEED_OFFSET + int(seed),
                    searcher=searcher, smdp=smdp, policy=policy)


def derive_seeds(seed: int, *streams: str) -> list[int]:
    """One 63-bit seed per named stream, a pure function of ``(seed, name)``."""
    return [int(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]).generate_state(1, np.uint64)[0]
                % (2**63)) for name in streams]
