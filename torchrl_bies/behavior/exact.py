"""The behaviour actor in arithmetic whose bits do not depend on the CPU, its SIMD kernels or its threads.

Why: torch's float32 kernels (ATen's ``ATEN_CPU_CAPABILITY`` paths, MKL's per-CPU GEMMs, their thread
splits) and numpy's dispatched transcendentals round differently on another instruction set, and one
flipped bit in an action sends a MuJoCo trajectory elsewhere: an AMD EPYC and an Intel Xeon drew different
datasets from the same snapshots. Computing in float64 alone does not fix it: a float64 GEMM is as
kernel-dependent, only smaller, and a value that lands near a float32 rounding boundary still flips.

What is exact here, and why:

- every layer's output is ``fl32(fl64(x·Wᵀ + b))``, the float32 rounding of the correctly rounded float64
  of the *exact* real dot product (inputs, weights and biases are float32, so each product is exact in
  float64). It is computed by a float64 GEMM (any kernel, any order, any thread count) and certified:
  the GEMM's error is at most ``γ_{K+1}·(|x|·|W|ᵀ + |b|)`` whatever the order (Higham, Thm 3.5, which
  also holds with FMA), so if both ends of that interval round to the same float32, that float32 is the
  answer; otherwise the element is recomputed with ``math.fsum`` (correctly rounded, order-free);
- the head (biased softplus scale, ``z = loc + scale·ε``, tanh, clamp, affine to the bounds) is computed
  in float64 and certified in the same way against a generous bound on the transcendental functions'
  error (16 ulp; glibc and numpy's SIMD versions are within 1–4), with a fallback in Python's
  ``decimal`` at 60 digits (software integer arithmetic, identical everywhere);
- the noise ε comes from the caller's ``numpy.random.Generator`` (PCG64 integer state, ziggurat normals:
  integer and IEEE-rounded operations in code that numpy does not dispatch per CPU);
- elementwise ``+ − × ÷``, comparisons and float64→float32 conversion are IEEE correctly rounded in every
  SIMD width, and no step fuses a multiply into an add.

The only inexact corner left is the ziggurat's tail, where numpy calls libm's ``exp``/``log1p``
(about one normal in 4,000): glibc's FMA and SSE variants agree to the bit except within a hair of a
rounding tie, and even then the action only changes if that last bit carries it over a float32 boundary.

The result of a row depends only on that row: the batch size does not change it.

Example:
    >>> import numpy as np
    >>> x = np.array([[1.0, 2.0]], np.float32)
    >>> w = np.array([[0.5, 0.25]], np.float32)
    >>> rounded_affine(x, w, np.array([0.1], np.float32))
    array([[1.1]], dtype=float32)
"""
from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np
import torch
from torch import nn

__all__ = ["rounded_affine", "ExactTanhNormalActor"]

_U = 2.0 ** -53  # unit roundoff of float64
_TINY = 1e-300  # absolute slack for underflow
_TRANSCENDENTAL_U = 32 * _U  # 16 ulp: a generous bound on exp, log1p, tanh in libm and numpy's SIMD loops
_SOFTPLUS_THRESHOLD = 20.0  # torch's softplus returns x above it


def rounded_affine(x: np.ndarray, weight: np.ndarray, bias: np.ndarray, relu: bool = False) -> np.ndarray:
    """``fl32(fl64(x @ weight.T + bias))`` per element, the same bits on every CPU; ``relu`` then zeroes
    the negatives (as ``+0.0``).

    Args:
        x: ``[B, K]`` float32 values (any float dtype holding float32 values).
        weight: ``[N, K]`` float32 values.
        bias: ``[N]`` float32 values.
        relu: apply ``max(·, 0)`` (elements certain to be ≤ 0 then need no exact check).
    """
    return _Affine(weight, bias)(np.asarray(x, np.float32), relu)


class _Affine:
    """One layer's float64 copies, made once."""

    def __init__(self, weight, bias):
        self.wt = np.asarray(weight, np.float32).astype(np.float64).T.copy()
        self.abs_wt = np.abs(self.wt)
        self.b = np.asarray(bias, np.float32).astype(np.float64)
        self.abs_b = np.abs(self.b)
        self.scale = (self.wt.shape[0] + 3) * _U * 1.01  # γ_{K+1} with room for the bound's own rounding

    def __call__(self, x32: np.ndarray, relu: bool) -> np.ndarray:
        x64 = x32.astype(np.float64)
        y = x64 @ self.wt + self.b
        err = self.scale * (np.abs(x64) @ self.abs_wt + self.abs_b) + 2 * _U * np.abs(y) + _TINY
        lo, hi = (y - err).astype(np.float32), (y + err).astype(np.float32)
        unsure = ~(lo == hi)  # NaN included
        if relu:
            unsure &= ~(hi <= 0)  # certainly ≤ 0: the ReLU makes it 0 whatever its bits
        for i, j in zip(*np.nonzero(unsure)):
            lo[i, j] = np.float32(math.fsum([*(x64[i] * self.wt[:, j]).tolist(), float(self.b[j])]))
        return np.where(lo > 0, lo, np.float32(0.0)) if relu else lo  # +0.0: np.maximum may keep a -0.0


def _exact_head(loc: float, raw: float, eps: float, c: float, min_val: float, scale_lb: float, lim: float,
                mid: float, half: float) -> np.float32:
    """The head's action in 60-digit decimal arithmetic, rounded as the fast path rounds."""
    with localcontext() as ctx:
        ctx.prec = 60
        s = raw + c  # the float64 sum, as the fast path defines it
        sp = Decimal(s) if s > _SOFTPLUS_THRESHOLD else (Decimal(s).exp() + 1).ln()
        scale = max(sp + Decimal(min_val), Decimal(scale_lb))
        z = Decimal(loc) + scale * Decimal(eps)
        if abs(z) > 100:  # tanh(z) is ±1 to far beyond 60 digits; the clamp decides
            t = Decimal(1 if z > 0 else -1)
        else:
            e2 = (2 * z).exp()
            t = (e2 - 1) / (e2 + 1)
        t = min(max(t, Decimal(-lim)), Decimal(lim))
        a = Decimal(mid) + Decimal(half) * t
        return np.float32(float(a))


class ExactTanhNormalActor:
    """The project's behaviour actor (:func:`~torchrl_bies.policies.actor.make_actor`: ReLU MLP →
    ``loc``, ``biased_softplus`` scale → TanhNormal within the bounds), evaluated with CPU-independent
    bits in numpy.

    Args:
        weights: the MLP's ``[out, in]`` float32 weight matrices, in order.
        biases: their float32 biases.
        low: lower action bounds.
        high: upper action bounds.
        softplus_bias: the scale mapping's input shift (``inv_softplus(bias - min_val)``).
        min_val: the scale mapping's offset.
        scale_lb: the lower clamp of the scale.
        tanh_eps: the safe tanh's margin (the action stays within ``±(1 - tanh_eps)`` before scaling).
    """

    def __init__(self, weights, biases, low, high, softplus_bias: float, min_val: float = 0.01,
                 scale_lb: float = 1e-4, tanh_eps: float = float(torch.finfo(torch.float32).resolution)):
        self.layers = [_Affine(w, b) for w, b in zip(weights, biases)]
        low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
        self.mid, self.half = (high + low) / 2, (high - low) / 2
        self.c, self.min_val, self.scale_lb = float(softplus_bias), float(min_val), float(scale_lb)
        self.lim = float(np.float32(1.0 - tanh_eps))  # torch clamps in float32
        self.act_dim = self.layers[-1].b.shape[0] // 2

    @classmethod
    def from_actor(cls, actor: nn.Module) -> "ExactTanhNormalActor":
        """Reads the weights and constants of an actor built by ``make_actor``."""
        linears = [m for m in actor.modules() if isinstance(m, nn.Linear)]
        others = [m for m in actor.modules() if isinstance(m, (nn.Tanh, nn.ELU, nn.SiLU, nn.GELU, nn.Sigmoid))]
        extractor = next(m for m in actor.modules() if type(m).__name__ == "NormalParamExtractor")
        mapping = extractor.scale_mapping
        if others or type(mapping).__name__ != "biased_softplus" or not linears:
            raise ValueError("ExactTanhNormalActor reads ReLU MLP actors with a biased_softplus scale "
                             "(torchrl_bies.policies.actor.make_actor)")
        dist = next(m for m in actor.modules() if hasattr(m, "distribution_kwargs")).distribution_kwargs
        return cls([m.weight.detach().numpy() for m in linears], [m.bias.detach().numpy() for m in linears],
                   dist["low"].numpy(), dist["high"].numpy(), mapping.bias, mapping.min_val, extractor.scale_lb)

    def __call__(self, obs: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """Actions ``[B, act_dim]`` (float32) for observations ``[B, obs_dim]`` and standard normal
        noise ``eps`` ``[B, act_dim]`` (zeros give the deterministic action ``tanh(loc)``)."""
        h = np.asarray(obs, np.float64).astype(np.float32)
        for k, layer in enumerate(self.layers):
            h = layer(h, relu=k < len(self.layers) - 1)
        loc, raw = h[:, :self.act_dim].astype(np.float64), h[:, self.act_dim:].astype(np.float64)
        eps = np.asarray(eps, np.float64)
        s = raw + self.c
        with np.errstate(over="ignore"):
            sp = np.where(s > _SOFTPLUS_THRESHOLD, s, np.log1p(np.exp(np.minimum(s, _SOFTPLUS_THRESHOLD))))
        sp_err = np.where(s > _SOFTPLUS_THRESHOLD, 0.0, 2 * _TRANSCENDENTAL_U * sp + _TINY)
        scale = np.maximum(sp + self.min_val, self.scale_lb)
        scale_err = sp_err + _U * scale
        prod = scale * eps
        z = loc + prod
        z_err = np.abs(eps) * scale_err + 2.02 * _U * (np.abs(prod) + np.abs(z))
        t = np.tanh(z)
        t_err = z_err + _TRANSCENDENTAL_U * np.abs(t) + _TINY
        t = np.clip(t, -self.lim, self.lim)
        a = self.mid + self.half * t
        a_err = np.abs(self.half) * t_err + 2.02 * _U * (np.abs(self.mid) + np.abs(a)) + _TINY
        lo, hi = (a - a_err).astype(np.float32), (a + a_err).astype(np.float32)
        out = lo
        for i, j in zip(*np.nonzero(~(lo == hi) & np.isfinite(a))):
            out[i, j] = _exact_head(float(loc[i, j]), float(raw[i, j]), float(eps[i, j]), self.c, self.min_val,
                                    self.scale_lb, self.lim, float(self.mid[j]), float(self.half[j]))
        return out
