"""Independent seeds for the independent random streams of one run.

A run seed is split with NumPy's ``SeedSequence`` so that, e.g., the ES
perturbations and the S-MDP's transition noise never share a stream (two
``torch.Generator`` seeded alike produce the same numbers).

Example:
    >>> a, b = derive_seeds(0, "searcher", "smdp")
    >>> a != b and derive_seeds(0, "searcher")[0] == a
    True
"""
from __future__ import annotations

import zlib

import numpy as np

__all__ = ["derive_seeds"]


def derive_seeds(seed: int, *streams: str) -> list[int]:
    """One 63-bit seed per named stream, a pure function of ``(seed, name)``."""
    return [int(np.random.SeedSequence([int(seed), zlib.crc32(name.encode())]).generate_state(1, np.uint64)[0]
                % (2**63)) for name in streams]
