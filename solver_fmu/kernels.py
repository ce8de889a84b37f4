"""Compiled (numba) loops where a profile showed they pay: the advection term of every stage
(numpy's chain of whole-array temporaries is 8× slower; :meth:`Grid.advection` stays the
definition it is tested against in ``tests/solver/test_operators.py``) and the CSR products of
the constraint's conjugate gradients (about 25 per step on a few thousand entries, where a
scipy.sparse product spends most of its time in Python dispatch). The separable heat step was
tried too and left to ``scipy.ndimage.correlate1d``, which is as fast.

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
