"""Compiled (numba) loops where a profile showed numpy's chains of whole-array temporaries cost
most: the advection term of every stage (8× faster than :meth:`Grid.advection`, which stays
the definition it is tested against in ``tests/solver/test_operators.py``). The separable heat
step was tried too and left to ``scipy.ndimage.correlate1d``, which is as fast.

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
