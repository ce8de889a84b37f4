"""Posterior summaries of decoded quantities: mean, std and ±2σ bands (paper §2.3).

One batched pass: the decoder runs over the ensemble in chunks and the first two moments
are accumulated (shifted sums, so large means do not cancel); nothing of size M × (field)
is kept. Works for any decoder ``decode(E) -> (M, ...)`` (pressure head, C_L, vorticity).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import ShapeError


@dataclass(frozen=True)
class Summary:
    """Ensemble mean, standard deviation (ddof 1) and the ±2σ band of a decoded quantity."""

    mean: np.ndarray
    std: np.ndarray

    @property
    def lower(self) -> np.ndarray:
        return self.mean - 2.0 * self.std

    @property
    def upper(self) -> np.ndarray:
        return self.mean + 2.0 * self.std


def summarize(E: np.ndarray, decode: Callable[[np.ndarray], np.ndarray], batch: int = 256
              ) -> Summary:
    """Mean/std/±2σ of ``decode`` over the members of E (M, n), in one chunked pass."""
    E = np.asarray(E)
    if E.ndim != 2 or E.shape[0] < 2:
        raise ShapeError("E", E.shape, "(M, n) with M >= 2")
    M = E.shape[0]
    shift = s1 = s2 = None
    for i in range(0, M, batch):
        D = np.asarray(decode(E[i:i + batch]), dtype=np.float64)
        if D.shape[0] != min(batch, M - i):
            raise ShapeError("decode(E)", D.shape, f"({min(batch, M - i)}, ...)")
        if shift is None:
            shift = D[0].copy()
            s1 = np.zeros_like(shift)
            s2 = np.zeros_like(shift)
        Dc = D - shift
        s1 += Dc.sum(axis=0)
        s2 += np.einsum("i...,i...->...", Dc, Dc)
    mean_c = s1 / M
    var = np.clip((s2 - M * mean_c**2) / (M - 1), 0.0, None)
    return Summary(shift + mean_c, np.sqrt(var))
