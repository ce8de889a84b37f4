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
from scipy.ndimage import correlate1d
from scipy.special import ive, roots_legendre

from .files import atomic_path, cache_dir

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


_cache_dir = cache_dir  # the name solver_fmu/run.py imports (see solver_fmu/files.py)
#: computed LGF tables are squares of a side that is a multiple of this (see :func:`lgf_table`)
LGF_SIDE_STEP = 64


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
        # one square table, its side rounded up to a multiple of 64: the few nearby sizes a run
        # asks for (the solver's and the wake's) then share it instead of computing one each
        side = -(-max(nx, ny) // LGF_SIDE_STEP) * LGF_SIDE_STEP
        full = _lgf_by_quadrature(side, side)
        table = full[:nx, :ny].copy()
        try:
            with atomic_path(cache / f"lgf_{side}x{side}.npy") as tmp:
                np.save(tmp, full)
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


def _fast_even(n: int) -> int:
    """Smallest even 2·3·5-smooth length ≥ n. FFTW is fastest on such sizes, and an odd last axis
    is slow for real transforms: one padded convolution of the 301 × 201 grid took 7.8 ms at
    625 × 405, 4.8 ms at 630 × 420 and 4.2 ms at 640 × 432 (scipy.fft at 625 × 405: 9.1 ms)."""
    m = max(2, n + (n % 2))
    while True:
        k = m
        for p in (2, 3, 5):
            while k % p == 0:
                k //= p
        if k == 1:
            return m
        m += 2


def padded_shape(nx: int, ny: int) -> tuple[int, int]:
    return (_fast_even(2 * nx - 1), _fast_even(2 * ny - 1))


def fft_workers() -> int:
    """FFT threads (``$LATENTGUST_FFT_WORKERS``, default 1: dataset workers run one case per core)."""
    try:
        return max(1, int(os.environ.get("LATENTGUST_FFT_WORKERS", "1")))
    except ValueError:
        return 1


def _wisdom_path() -> Path:
    """FFTW wisdom file of this machine kind (plans are timed on the CPU they run on)."""
    import platform

    import pyfftw

    model = platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), model)
    except OSError:
        pass
    tag = "".join(c if c.isalnum() else "_" for c in f"{model}_{pyfftw.__version__}")
    return _cache_dir() / f"fftw_wisdom_{tag}.npz"


@functools.lru_cache(maxsize=1)
def _import_wisdom() -> None:
    """Load the saved FFTW wisdom once per process: measured plans then cost nothing to make
    (an unreadable or foreign file is ignored; FFTW re-measures)."""
    import pyfftw

    try:
        with np.load(_wisdom_path(), allow_pickle=False) as f:
            pyfftw.import_wisdom(tuple(f[k].tobytes() for k in ("double", "single", "longdouble")))
    except (OSError, ValueError, KeyError, TypeError):
        pass


def _export_wisdom() -> None:
    """Save the process's FFTW wisdom (atomically: a crash leaves the old file or none)."""
    import pyfftw

    path = _wisdom_path()
    wisdom = dict(zip(("double", "single", "longdouble"), pyfftw.export_wisdom(), strict=True))
    try:
        with atomic_path(path) as tmp:
            np.savez(tmp, **{k: np.frombuffer(v, np.uint8) for k, v in wisdom.items()})
    except OSError:
        pass


class RealConvolution:
    """Zero-padded real 2D transforms of one padded shape, planned once by FFTW (pyFFTW) on
    aligned work arrays: ``forward`` embeds a field in the padding, ``apply`` returns the
    (cropped) inverse transform of its spectrum times a symbol. Plans are measured once per shape
    (FFTW keeps the wisdom, saved to the cache for the next process); each instance owns its
    buffers.

    The transforms are pruned: the padding's zero rows are never transformed along axis 1, nor
    are the rows nobody reads. The forward pass transforms along axis 1 only the ``rows`` that
    can hold a source (default: the field's), then along axis 0; the inverse along axis 0, then
    along axis 1 only the ``out_rows`` that ``apply`` may return (default: the field's). For the
    solver's 301 × 201 grid in 600 × 400 that is about half of each axis-1 pass."""

    def __init__(self, shape: tuple[int, int], pshape: tuple[int, int], workers: int = 1,
                 rows: tuple[int, int] | None = None, out_rows: tuple[int, int] | None = None) -> None:
        import time

        import pyfftw

        _import_wisdom()
        started = time.perf_counter()
        self.shape = shape
        self.pshape = px, py = pshape
        self.rows = r0, r1 = rows if rows is not None else (0, shape[0])
        self.out_rows = o0, o1 = out_rows if out_rows is not None else (0, shape[0])
        if not (0 <= r0 < r1 <= px and 0 <= o0 < o1 <= px and shape[1] <= py):
            raise ValueError(f"rows {self.rows} / out_rows {self.out_rows} / shape {shape} do not fit {pshape}")
        qy = py // 2 + 1
        # forward plans must keep their inputs (the zero padding is written once)
        keep = dict(threads=workers, flags=("FFTW_MEASURE",))
        scratch = dict(threads=workers, flags=("FFTW_MEASURE", "FFTW_DESTROY_INPUT"))
        self._in = pyfftw.empty_aligned((r1 - r0, py), dtype=np.float64)  # the source rows
        self._spec0 = pyfftw.zeros_aligned((px, qy), dtype=np.complex128)  # rows outside ``rows`` stay zero
        self._spec = pyfftw.empty_aligned((px, qy), dtype=np.complex128)
        self._out = pyfftw.empty_aligned((o1 - o0, py), dtype=np.float64)
        self._fwd_rows = pyfftw.FFTW(self._in, self._spec0[r0:r1], axes=(1,), **keep)
        self._fwd_cols = pyfftw.FFTW(self._spec0, self._spec, axes=(0,), **keep)
        self._inv_cols = pyfftw.FFTW(self._spec, self._spec, axes=(0,), direction="FFTW_BACKWARD", **scratch)
        self._inv_rows = pyfftw.FFTW(self._spec[o0:o1], self._out, axes=(1,), direction="FFTW_BACKWARD", **scratch)
        # planning may scribble on the buffers; the padding stays zero from here on
        self._in[:] = 0.0
        self._spec0[:] = 0.0
        if time.perf_counter() - started > 0.02:  # FFTW measured new plans: keep them
            _export_wisdom()
        self._last: tuple[slice, slice] | None = None

    def _transform(self) -> np.ndarray:
        self._fwd_rows()
        self._fwd_cols()
        return self._spec

    def forward(self, field: np.ndarray, drop_ring: bool = False) -> np.ndarray:
        """Spectrum of ``field`` zero-padded (a view of an internal buffer: use before the next
        call); ``drop_ring``: of its interior nodes only (the boundary ring taken as zero)."""
        nx, ny = self.shape
        r0, r1 = self.rows
        b = min(r1, nx)
        if (r0, b) != (0, nx) and (np.any(field[:r0]) or np.any(field[b:])):
            raise ValueError(f"field has sources outside the transformed rows {self.rows}")
        self._in[: b - r0, :ny] = field[r0:b]
        if drop_ring:
            for i in (0, nx - 1):
                if r0 <= i < r1:
                    self._in[i - r0, :ny] = 0.0
            self._in[:, [0, ny - 1]] = 0.0
        return self._transform()

    def forward_local(self, i0: int, j0: int, local: np.ndarray) -> np.ndarray:
        """Spectrum of a field that is zero except for ``local`` at nodes (i0…, j0…), inside the
        transformed rows; only the previous local block is cleared (use instead of
        :meth:`forward`, not mixed with it)."""
        r0, r1 = self.rows
        if i0 < r0 or i0 + local.shape[0] > r1:
            raise ValueError(f"local rows {i0}…{i0 + local.shape[0] - 1} leave the transformed rows {self.rows}")
        if self._last is not None:
            self._in[self._last] = 0.0
        self._last = (slice(i0 - r0, i0 - r0 + local.shape[0]), slice(j0, j0 + local.shape[1]))
        self._in[self._last] = local
        return self._transform()

    def apply(self, symbol: np.ndarray, window: tuple[slice, slice] | None = None) -> np.ndarray:
        """Inverse transform of ``symbol ×`` the last forward spectrum, cropped to ``window``
        (default: the first ``shape`` nodes), whose rows must lie in ``out_rows``."""
        o0, o1 = self.out_rows
        rows, cols = window if window is not None else (slice(0, self.shape[0]), slice(0, self.shape[1]))
        if rows.start < o0 or rows.stop > o1:
            raise ValueError(f"window rows {rows.start}…{rows.stop - 1} leave the inverse-transformed rows "
                             f"{self.out_rows}")
        np.multiply(self._spec, symbol, out=self._spec)
        self._inv_cols()
        self._inv_rows()
        return self._out[rows.start - o0 : rows.stop - o0, cols].copy()


class FreeSpacePoisson:
    """ψ = −L_h⁻¹ ω in an unbounded domain, for node fields of shape (nx, ny) and spacing h.

    ``interior=True`` takes the source on the interior nodes only (its boundary ring is ignored:
    the solver's vorticity vanishes there). Offsets then span |d| ≤ n − 2, so the circular
    convolution needs length 2n − 3 instead of 2n − 1: 600 × 400 instead of 640 × 432 for the
    paper's 301 × 201 grid, the sizes FFTW is fastest on (≈ 10 % less per transform pair).
    """

    def __init__(self, nx: int, ny: int, h: float, interior: bool = False) -> None:
        self.shape = (nx, ny)
        self.h = h
        self.interior = interior
        self.workers = fft_workers()
        reach = (nx - 1, ny - 1) if interior else (nx, ny)  # largest |offset| + 1 per axis
        self.pshape = padded_shape(*reach)
        kernel = circulant_embedding(lgf_table(*reach), self.pshape)
        self.symbol = sfft.rfft2(kernel) * h * h  # ψ̂ = symbol · ω̂
        self._fft = RealConvolution(self.shape, self.pshape, self.workers)

    def solve(self, omega: np.ndarray) -> np.ndarray:
        """Streamfunction of vorticity ``omega`` (free-space, ψ(0,0)-normalised LGF)."""
        self._fft.forward(omega, drop_ring=self.interior)
        return self._fft.apply(self.symbol)


def heat_kernel_1d(a: float, tol: float = 1e-15) -> np.ndarray:
    """e^{−2a} I_m(2a), |m| ≤ M: the exact 1D lattice heat kernel e^{a ∂²} (a = ντ/h²), truncated
    where it falls below ``tol``; the 2D kernel e^{aL} is its tensor product."""
    m = 1
    while ive(m, 2 * a) > tol:
        m += 1
    return ive(np.arange(-m, m + 1), 2 * a)


def kernel_table(nx: int, ny: int, h: float, a: float = 0.0) -> np.ndarray:
    """K(m, n) = h² (G ∗ e^{aL} δ)(m, n) for 0 ≤ m < nx, 0 ≤ n < ny: the streamfunction of a unit
    node vorticity after a heat step a = ντ/h² (a = 0: h²G). Formed by direct convolution of the
    LGF table with the 1D heat kernels, so it is exact at every offset."""
    if a == 0.0:
        return h * h * lgf_table(nx, ny)
    k = heat_kernel_1d(a)
    m = len(k) // 2
    g = lgf_table(nx + m, ny + m)
    full = g[np.abs(np.arange(-(nx + m - 1), nx + m))][:, np.abs(np.arange(-(ny + m - 1), ny + m))]
    full = correlate1d(correlate1d(full, k, axis=0, mode="constant"), k, axis=1, mode="constant")
    return h * h * full[nx + m - 1 : 2 * nx + m - 1, ny + m - 1 : 2 * ny + m - 1]


def _offsets(p: int, n: int, last_positive: int) -> np.ndarray:
    """|offset| held by each index of a circular buffer of length ``p`` whose indices up to
    ``last_positive`` carry offsets 0, 1, … and the rest the negative ones (clipped to the
    table: the gap between the two ranges is never used)."""
    d = np.arange(p)
    return np.minimum(np.abs(np.where(d <= last_positive, d, d - p)), n - 1)


class BoxPoisson:
    """Free-space ψ = h²(G ∗ ω) of a source on the whole (nx, ny) grid, wanted only at the nodes
    of a fixed ``box`` (i0, i1, j0, j1): the transpose of :class:`CompactPoisson`'s problem, with
    transforms of the same size (the target offsets span the box, not the grid). Used for the
    surface pressure, which is probed next to the body only."""

    def __init__(self, shape: tuple[int, int], box: tuple[int, int, int, int], h: float) -> None:
        nx, ny = shape
        i0, i1, j0, j1 = box
        if not (0 <= i0 < i1 <= nx and 0 <= j0 < j1 <= ny):
            raise ValueError(f"box {box} is not inside the grid {shape}")
        self.shape, self.box = shape, box
        self.pshape = px, py = (_fast_even(nx + i1 - i0 - 1), _fast_even(ny + j1 - j0 - 1))
        # source s and target t sit at buffer indices s and t; t − s lies in [i0 − (nx − 1), i1 − 1]
        table = kernel_table(nx, ny, h)
        self.spectrum = sfft.rfft2(table[np.ix_(_offsets(px, nx, i1 - 1), _offsets(py, ny, j1 - 1))])
        self._window = (slice(i0, i1), slice(j0, j1))
        self._fft = RealConvolution(shape, self.pshape, fft_workers(), out_rows=(i0, i1))

    def solve(self, omega: np.ndarray) -> np.ndarray:
        """ψ on the box's nodes, shape (i1 − i0, j1 − j0)."""
        self._fft.forward(omega)
        return self._fft.apply(self.spectrum, self._window)


class CompactPoisson:
    """Streamfunction on the whole (nx, ny) grid of a source that vanishes outside a fixed
    ``box`` (i0, i1, j0, j1), for each kernel table K(m, n) of ``tables`` (:func:`kernel_table`).

    A circular convolution of length L reproduces the linear one for every target in the grid
    and source in the box once L ≥ n + (box width) − 1, so the transforms have about 40 % of
    the points of :class:`FreeSpacePoisson`'s (2n − 1). Used for the surface-force corrections:
    the body's forcing lives on a small patch."""

    def __init__(self, shape: tuple[int, int], box: tuple[int, int, int, int], tables: list[np.ndarray]) -> None:
        nx, ny = shape
        i0, i1, j0, j1 = box
        if not (0 <= i0 < i1 <= nx and 0 <= j0 < j1 <= ny):
            raise ValueError(f"box {box} is not inside the grid {shape}")
        self.shape, self.box = shape, box
        self.pshape = (_fast_even(nx + i1 - i0 - 1), _fast_even(ny + j1 - j0 - 1))
        px, py = self.pshape
        # buffer index = grid index; offset d = target − source lies in [−(i1 − 1), nx − 1 − i0]
        dx, dy = _offsets(px, nx, nx - 1 - i0), _offsets(py, ny, ny - 1 - j0)
        self.spectra = [sfft.rfft2(t[np.ix_(dx, dy)]) for t in tables]
        self._fft = RealConvolution(shape, self.pshape, fft_workers(), rows=(i0, i1))

    def solve(self, which: int, i0: int, j0: int, local: np.ndarray) -> np.ndarray:
        """K_which ∗ s on the grid, for s = ``local`` at nodes (i0…, j0…) (inside the box)."""
        b0, b1, c0, c1 = self.box
        if i0 < b0 or j0 < c0 or i0 + local.shape[0] > b1 or j0 + local.shape[1] > c1:
            raise ValueError(f"source block at ({i0}, {j0}) of shape {local.shape} leaves the box {self.box}")
        self._fft.forward_local(i0, j0, local)
        return self._fft.apply(self.spectra[which])
