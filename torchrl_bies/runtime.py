"""Process-wide numeric settings the entry points apply (``examples/``, ``benchmarks/``).

A trained ensemble carries weights and activations of ~1e-39 and below (weight decay
drives them there). On x86 CPUs arithmetic on such *denormal* floats is many times
slower than on normal ones: on the hopper-medium S-MDP one training minibatch took
46 ms with denormals and 30 ms flushed to zero (1 thread; a fresh ensemble: 24 ms),
and the real trainings slowed down epoch after epoch. Flushing them to zero changes
nothing that matters at float32 precision.

Call :func:`flush_denormals` once at the start of your own scripts too.

Example:
    >>> from torchrl_bies.runtime import flush_denormals
    >>> flush_denormals() in (True, False)
    True
"""
from __future__ import annotations

import torch

__all__ = ["flush_denormals"]


def flush_denormals() -> bool:
    """Denormal floats are flushed to zero on CPU from now on (this process); ``False`` where the
    CPU does not support it (the setting does not concern CUDA kernels)."""
    return torch.set_flush_denormal(True)
