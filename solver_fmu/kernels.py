"""Compiled (numba) loops where a profile showed they pay: the advection term of every stage
(numpy's chain of whole-array temporaries is 8× slower; :meth:`Grid.advection` stays the
definition it is tested against in ``tests/solver/test_operators.py``) and the CSR products of
the constraint's conjugate gradients (about 25 per step on a few thousand entries, where a
scipy.sparse product spends most of its time in Python dispatch), and the separable heat step
(four per step: 0.3 ms against 1.5 ms for two ``scipy.ndimage.correlate1d`` passes, for the
kernels of up to :data:`HEAT_REACH` nodes a side that every gust case uses; wider kernels stay
with ``correlate1d``, which is the definition the compiled loop is tested against), and the
divergence of the Lamb vector that the diagnostics' pressure solve needs at every stored step.

Compiled once per machine (``cache=True`` keeps the machine code next to this file).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def advection(omega: np.ndarray, psi: np.ndarray, u_inf: float, v_inf: float, h: float,
              r: np.ndarray) -> np.ndarray:
    """``r`` = −curl(ω ẑ × u) at the interior nodes for u = U + ∇×ψẑ (zero on the boundary
    ring): :meth:`Grid.advection` in three passes (face velocities, face Lamb vector, curl)."""
    nx, ny = omega.shape
    inv_h = 1.0 / h
    u = np.empty((nx, ny - 1))  # u faces (i, j + ½)
    for i in range(nx):
        for j in range(ny - 1):
            u[i, j] = (psi[i, j + 1] - psi[i, j]) * inv_h + u_inf
    v = np.empty((nx - 1, ny))  # v faces (i + ½, j)
    for i in range(nx - 1):
        for j in range(ny):
            v[i, j] = (psi[i, j] - psi[i + 1, j]) * inv_h + v_inf
    # 8 × the Lamb vector: qx = −8ωv at the interior u faces, qy = 8ωu at the interior v faces
    qx = np.empty((nx - 2, ny - 1))
    for a in range(nx - 2):
        i = a + 1
        for j in range(ny - 1):
            qx[a, j] = ((v[i - 1, j] + v[i - 1, j + 1]) + (v[i, j] + v[i, j + 1])) * (omega[i, j + 1] + omega[i, j])
    qy = np.empty((nx - 1, ny - 2))
    for i in range(nx - 1):
        for b in range(ny - 2):
            j = b + 1
            qy[i, b] = ((u[i, j - 1] + u[i + 1, j - 1]) + (u[i, j] + u[i + 1, j])) * (omega[i + 1, j] + omega[i, j])
    scale = -0.125 * inv_h
    r[0, :] = 0.0
    r[nx - 1, :] = 0.0
    for i in range(1, nx - 1):
        r[i, 0] = 0.0
        r[i, ny - 1] = 0.0
        for j in range(1, ny - 1):
            r[i, j] = ((qy[i, j - 1] - qy[i - 1, j - 1]) + qx[i - 1, j] - qx[i - 1, j - 1]) * scale
    return r


#: Widest heat kernel (nodes either side of the centre) the compiled loop takes: the kernel is
#: passed as a tuple, whose length numba compiles in, so the tap loop unrolls and the loop over a
#: row vectorises; beyond about 8 taps LLVM stops unrolling and the loop is slower than
#: ``correlate1d``.
HEAT_REACH = 8


@njit(cache=True, boundscheck=False)
def heat(w: np.ndarray, taps: tuple) -> np.ndarray:
    """k ⊗ k ∗ w with zero values outside the array (``correlate1d`` twice, mode "constant") for
    the symmetric kernel k(±d) = ``taps[d]``, d = 0…M. Pass 1 combines whole rows (axis 0), pass 2
    slides along each row."""
    nx, ny = w.shape
    tmp = np.empty((nx, ny))
    out = np.empty((nx, ny))
    m = len(taps) - 1
    c0 = taps[0]
    for i in range(nx):
        if i >= m and i + m < nx:
            for j in range(ny):
                s = c0 * w[i, j]
                for d in range(1, m + 1):
                    s += taps[d] * (w[i - d, j] + w[i + d, j])
                tmp[i, j] = s
        else:  # rows within the kernel's reach of an edge: the missing neighbours are zero
            for j in range(ny):
                tmp[i, j] = c0 * w[i, j]
            for d in range(1, m + 1):
                c = taps[d]
                a, b = i - d, i + d
                if a >= 0 and b < nx:
                    for j in range(ny):
                        tmp[i, j] += c * (w[a, j] + w[b, j])
                elif a >= 0:
                    for j in range(ny):
                        tmp[i, j] += c * w[a, j]
                elif b < nx:
                    for j in range(ny):
                        tmp[i, j] += c * w[b, j]
    row = np.zeros(ny + 2 * m)  # one row of pass 1 between m zeros either side
    for i in range(nx):
        row[m : m + ny] = tmp[i]
        for j in range(ny):
            s = c0 * row[m + j]
            for d in range(1, m + 1):
                s += taps[d] * (row[m + j - d] + row[m + j + d])
            out[i, j] = s
    return out


@njit(cache=True)
def lamb_divergence(omega: np.ndarray, u: np.ndarray, v: np.ndarray, h: float, out: np.ndarray) -> np.ndarray:
    """``out`` = ∇·(−ω ẑ × u) at the cell centres, shape (nx − 1, ny − 1), from ω on the nodes and
    u, v on their faces: :meth:`Grid.divergence` of minus :meth:`Grid.lamb` (the pressure
    Poisson source of the diagnostics) in one pass."""
    nx, ny = omega.shape
    inv_h = 1.0 / h
    for i in range(nx - 1):
        for j in range(ny - 1):
            # −qx = ω_u v̄ on the u faces (i, j + ½) and (i + 1, j + ½); zero on the edge columns
            ex0 = 0.0
            if i >= 1:
                ex0 = (0.5 * (omega[i, j + 1] + omega[i, j])) * (
                    0.25 * (v[i - 1, j] + v[i, j] + v[i - 1, j + 1] + v[i, j + 1]))
            ex1 = 0.0
            if i + 1 <= nx - 2:
                ex1 = (0.5 * (omega[i + 1, j + 1] + omega[i + 1, j])) * (
                    0.25 * (v[i, j] + v[i + 1, j] + v[i, j + 1] + v[i + 1, j + 1]))
            # −qy = −ω_v ū on the v faces (i + ½, j) and (i + ½, j + 1); zero on the edge rows
            ey0 = 0.0
            if j >= 1:
                ey0 = -(0.5 * (omega[i + 1, j] + omega[i, j])) * (
                    0.25 * (u[i, j - 1] + u[i + 1, j - 1] + u[i, j] + u[i + 1, j]))
            ey1 = 0.0
            if j + 1 <= ny - 2:
                ey1 = -(0.5 * (omega[i + 1, j + 1] + omega[i, j + 1])) * (
                    0.25 * (u[i, j] + u[i + 1, j] + u[i, j + 1] + u[i + 1, j + 1]))
            out[i, j] = (ex1 - ex0 + ey1 - ey0) * inv_h
    return out


@njit(cache=True)
def csr_matvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x for A in CSR form (repeated column indices add up)."""
    n = len(indptr) - 1
    y = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            acc += data[k] * x[indices[k]]
        y[i] = acc
    return y


@njit(cache=True)
def csr_rmatvec(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, x: np.ndarray,
                n_cols: int) -> np.ndarray:
    """Aᵀ x for A in CSR form with ``n_cols`` columns."""
    y = np.zeros(n_cols)
    for i in range(len(indptr) - 1):
        xi = x[i]
        for k in range(indptr[i], indptr[i + 1]):
            y[indices[k]] += data[k] * xi
    return y
