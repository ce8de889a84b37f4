"""Lattice Green's function of the 5-point Laplacian and the unbounded-domain Poisson solver.

G solves −L G = δ on the infinite unit lattice with G(0, 0) = 0 (L the 5-point Laplacian):

    G(m, n) = (1/2π) ∫₀^π [e^{−|n|λ(θ)} cos(mθ) − 1] / sinh λ(θ) dθ,   cosh λ = 2 − cos θ,

evaluated for the whole table by one Gauss–Legendre rule (the m- and n-dependence separate);
its far field is checked against the Martinsson–Rodin (2002) expansion in the tests. The free-space solution of
−L_h ψ = ω on a grid of spacing h is ψ = h² (G ∗ ω), computed by a zero-padded FFT convolution:
no far-field boundary condition and no confining box (Liska & Colonius 2014).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import scipy.fft as sfft
from scipy.special import roots_legendre

EULER_GAMMA = 0.5772156649015329


def _lgf_by_quadrature(nx: int, ny: int, nodes: int = 6000) -> np.ndarray:
    """All G(m, n), 0 ≤ m < nx, 0 ≤ n < ny, by one Gauss–Legendre rule on θ ∈ [0, π]:
    the m- and n-dependence separate, so the table is one matrix product."""
    x, w = roots_legendre(nodes)
    theta = 0.5 * np.pi * (x + 1.0)
    w = 0.5 * np.pi * w
    lam = 2.0 * np.arcsinh(np.sin(0.5 * theta))  # cosh λ = 2 − cos θ, without cancellation
    ws = w / np.sinh(lam)
    cos_m = np.cos(np.outer(np.arange(nx), theta))
    exponent = np.outer(np.arange(ny), lam)
    # e^{-40} is far below round-off of G; clipping also avoids slow subnormal arithmetic
    exp_n = np.where(exponent < 40.0, np.exp(-np.minimum(exponent, 40.0)), 0.0)
    return ((cos_m * ws) @ exp_n.T - ws.sum()) / (2.0 * np.pi)


def lgf_asymptotic(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Far-field expansion −(1/2π)(ln r + γ + (3/2) ln 2) + (x⁴ − 6x²y² + y⁴)/(24π r⁶) + O(r⁻⁴)."""
    x, y = np.asarray(m, float), np.asarray(n, float)
    r2 = x * x + y * y
    lead = -(0.5 * np.log(r2) + EULER_GAMMA + 1.5 * np.log(2.0)) / (2.0 * np.pi)
    return lead + (x**4 - 6 * x * x * y * y + y**4) / (24.0 * np.pi * r2**3)


def _cache_dir() -> Path:
    root = os.environ.get("LATENTGUST_CACHE") or Path.home() / ".cache" / "latentgust"
    return Path(root)


@functools.lru_cache(maxsize=8)
def lgf_table(nx: int, ny: int) -> np.ndarray:
    """G(m, n) for 0 ≤ m < nx, 0 ≤ n < ny (unit lattice, −L G = δ, G(0,0) = 0).

    Tables are cached on disk (``$LATENTGUST_CACHE`` or ``~/.cache/latentgust``); a larger
    cached table serves smaller requests."""
    cache = _cache_dir()
    for path in sorted(cache.glob("lgf_*x*.npy")) if cache.is_dir() else []:
        try:
            cx, cy = (int(v) for v in path.stem[4:].split("x"))
            if cx >= nx and cy >= ny:
                table = np.load(path)[:nx, :ny].copy()
                break
        except (ValueError, OSError):
            continue
    else:
        table = _lgf_by_quadrature(max(nx, ny), max(nx, ny))[:nx, :ny].copy()
        try:
            cache.mkdir(parents=True, exist_ok=True)
            side = max(nx, ny)
            full = _lgf_by_quadrature(side, side) if (nx, ny) != (side, side) else table
            tmp = cache / f".lgf_{side}x{side}.{os.getpid()}.npy"
            np.save(tmp, full)
            os.replace(tmp, cache / f"lgf_{side}x{side}.npy")
        except OSError:
            pass
    table.setflags(write=False)
    return table


def circulant_embedding(table: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Arrange a kernel k(m, n) = table[|m|, |n|] on a periodic grid of ``shape`` so that a
    circular convolution equals the linear one for supports of size ≤ (table.shape)."""
    px, py = shape
    nx, ny = table.shape
    if px < 2 * nx - 1 or py < 2 * ny - 1:
        raise ValueError(f"padded shape {shape} too small for kernel table {table.shape}")
    # offset of padded index i is i (i < n) or i − p (wrapped); unused gaps take the edge value
    mi = np.minimum(np.minimum(np.arange(px), px - np.arange(px)), nx - 1)
    ni = np.minimum(np.minimum(np.arange(py), py - np.arange(py)), ny - 1)
    out = np.empty(shape)
    out[:, :] = table[np.ix_(mi, ni)]
    return out


def padded_shape(nx: int, ny: int) -> tuple[int, int]:
    return (sfft.next_fast_len(2 * nx - 1, real=True), sfft.next_fast_len(2 * ny - 1, real=True))


def fft_workers() -> int:
    """FFT threads (``$LATENTGUST_FFT_WORKERS``, default 1: dataset workers run one case per core)."""
    try:
        return max(1, int(os.environ.get("LATENTGUST_FFT_WORKERS", "1")))
    except ValueError:
        return 1


class FreeSpacePoisson:
    """ψ = −L_h⁻¹ ω in an unbounded domain, for node fields of shape (nx, ny) and spacing h.

    Also exposes the Fourier symbol so that other translation-invariant operators (the exact
    discrete heat kernel) can be fused with it in one transform.
    """

    def __init__(self, nx: int, ny: int, h: float) -> None:
        self.shape = (nx, ny)
        self.h = h
        self.workers = fft_workers()
        self.pshape = padded_shape(nx, ny)
        kernel = circulant_embedding(lgf_table(nx, ny), self.pshape)
        self.symbol = sfft.rfft2(kernel) * h * h  # ψ̂ = symbol · ω̂
        px, py = self.pshape
        kx = 2 * np.pi * np.fft.fftfreq(px)[:, None]
        ky = 2 * np.pi * np.fft.rfftfreq(py)[None, :]
        #: Fourier symbol of −L on the unit lattice (for heat kernels e^{aL})
        self.minus_laplacian_symbol = (2 - 2 * np.cos(kx)) + (2 - 2 * np.cos(ky))

    def forward(self, field: np.ndarray) -> np.ndarray:
        return sfft.rfft2(field, s=self.pshape, workers=self.workers)

    def inverse(self, spectrum: np.ndarray) -> np.ndarray:
        nx, ny = self.shape
        return sfft.irfft2(spectrum, s=self.pshape, workers=self.workers)[:nx, :ny]

    def solve(self, omega: np.ndarray) -> np.ndarray:
        """Streamfunction of vorticity ``omega`` (free-space, ψ(0,0)-normalised LGF)."""
        return self.inverse(self.symbol * self.forward(omega))

    def heat_symbol(self, a: float) -> np.ndarray:
        """Symbol of the exact discrete heat kernel e^{a L} (a = ν τ / h²)."""
        return np.exp(-a * self.minus_laplacian_symbol)
