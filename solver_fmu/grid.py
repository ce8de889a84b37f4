"""Staggered Cartesian grid and its discrete operators (MAC layout, spacing h).

Nodes (x_i, y_j) = (x₀ + i h, y₀ + j h) carry vorticity ω and streamfunction ψ; u lives on
vertical faces (x_i, y_j + h/2), v on horizontal faces (x_i + h/2, y_j), pressure at cell centres.
With u = ∂ψ/∂y, v = −∂ψ/∂x and ω = ∂v/∂x − ∂u/∂y the discrete curl of the velocity is −L ψ
(L the 5-point Laplacian) and the velocity is discretely divergence-free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class Grid:
    x0: float
    y0: float
    h: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        if self.nx < 8 or self.ny < 8:
            raise ConfigError("grid", (self.nx, self.ny), "at least 8 × 8 nodes")
        if not self.h > 0:
            raise ConfigError("dx", self.h, "a positive spacing")

    @classmethod
    def covering(cls, domain: tuple[float, float, float, float], h: float) -> Grid:
        """Grid whose nodes include x_min and y_min and cover the domain."""
        x0, x1, y0, y1 = domain
        nx = int(round((x1 - x0) / h)) + 1
        ny = int(round((y1 - y0) / h)) + 1
        return cls(x0, y0, h, nx, ny)

    # -- coordinates ----------------------------------------------------------------------
    @property
    def xn(self) -> np.ndarray:
        return self.x0 + self.h * np.arange(self.nx)

    @property
    def yn(self) -> np.ndarray:
        return self.y0 + self.h * np.arange(self.ny)

    def u_coords(self) -> tuple[np.ndarray, np.ndarray]:
        """Coordinates of u faces, shape (nx, ny−1)."""
        return np.meshgrid(self.xn, self.yn[:-1] + 0.5 * self.h, indexing="ij")

    def v_coords(self) -> tuple[np.ndarray, np.ndarray]:
        """Coordinates of v faces, shape (nx−1, ny)."""
        return np.meshgrid(self.xn[:-1] + 0.5 * self.h, self.yn, indexing="ij")

    def node_coords(self) -> tuple[np.ndarray, np.ndarray]:
        return np.meshgrid(self.xn, self.yn, indexing="ij")

    # -- operators ------------------------------------------------------------------------
    def velocity(self, psi: np.ndarray, U: tuple[float, float] = (0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) on faces from ψ on nodes, plus a uniform stream U."""
        inv_h = 1.0 / self.h
        u = (psi[:, 1:] - psi[:, :-1]) * inv_h
        v = (psi[:-1, :] - psi[1:, :]) * inv_h
        if U[0]:
            u += U[0]
        if U[1]:
            v += U[1]
        return u, v

    def curl(self, fu: np.ndarray, fv: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Node field ∂f_v/∂x − ∂f_u/∂y of a face field; zero on the boundary ring."""
        w = np.zeros((self.nx, self.ny)) if out is None else out
        if out is not None:
            w[0, :] = w[-1, :] = 0.0
            w[:, 0] = w[:, -1] = 0.0
        inv_h = 1.0 / self.h
        w[1:-1, 1:-1] = (fv[1:, 1:-1] - fv[:-1, 1:-1] - fu[1:-1, 1:] + fu[1:-1, :-1]) * inv_h
        return w

    def lamb(self, omega: np.ndarray, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lamb vector ω ẑ × u = (−ω v, ω u) on the u and v faces (products of averages)."""
        qx = np.zeros_like(u)
        qy = np.zeros_like(v)
        w_u = 0.5 * (omega[:, 1:] + omega[:, :-1])  # ω at u faces
        w_v = 0.5 * (omega[1:, :] + omega[:-1, :])  # ω at v faces
        v_at_u = 0.25 * (v[:-1, :-1] + v[1:, :-1] + v[:-1, 1:] + v[1:, 1:])
        u_at_v = 0.25 * (u[:-1, :-1] + u[1:, :-1] + u[:-1, 1:] + u[1:, 1:])
        qx[1:-1, :] = -w_u[1:-1, :] * v_at_u
        qy[:, 1:-1] = w_v[:, 1:-1] * u_at_v
        return qx, qy

    def advection(self, omega: np.ndarray, psi: np.ndarray, U: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """−curl(ω ẑ × u) at the nodes for u = U + ∇×ψẑ: the composition of :meth:`velocity`,
        :meth:`lamb` and :meth:`curl`, with the averages folded together (fewer full-size passes)."""
        h = self.h
        u = psi[:, 1:] - psi[:, :-1]
        u *= 1.0 / h
        if U[0]:
            u += U[0]
        v = psi[:-1, :] - psi[1:, :]
        v *= 1.0 / h
        if U[1]:
            v += U[1]
        vs = v[:, :-1] + v[:, 1:]  # 2 × v averaged along y, at cell centres
        us = u[:-1, :] + u[1:, :]  # 2 × u averaged along x, at cell centres
        qx = vs[:-1] + vs[1:]  # 4 × v at the interior u faces
        qx *= omega[1:-1, 1:] + omega[1:-1, :-1]  # × 2ω there
        qy = us[:, :-1] + us[:, 1:]  # 4 × u at the interior v faces
        qy *= omega[1:, 1:-1] + omega[:-1, 1:-1]
        # Lamb vector (−ω v, ω u) = (−qx, qy)/8; minus its curl at the interior nodes
        r = np.zeros_like(omega)
        ri = r[1:-1, 1:-1]
        np.subtract(qy[1:, :], qy[:-1, :], out=ri)
        ri += qx[:, 1:]
        ri -= qx[:, :-1]
        ri *= -0.125 / h
        return r

    def cell_velocity(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Face velocities averaged to the cell centres, each of shape (nx−1, ny−1)."""
        return 0.5 * (u[1:, :] + u[:-1, :]), 0.5 * (v[:, 1:] + v[:, :-1])

    def divergence(self, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
        """Cell-centre divergence of a face field, shape (nx−1, ny−1)."""
        return (qx[1:, :] - qx[:-1, :] + qy[:, 1:] - qy[:, :-1]) / self.h

    def laplacian(self, f: np.ndarray) -> np.ndarray:
        """5-point Laplacian on the interior (zero on the boundary ring)."""
        out = np.zeros_like(f)
        out[1:-1, 1:-1] = (
            f[2:, 1:-1] + f[:-2, 1:-1] + f[1:-1, 2:] + f[1:-1, :-2] - 4 * f[1:-1, 1:-1]
        ) / self.h**2
        return out

    def index_of(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x - self.x0) / self.h)), int(round((y - self.y0) / self.h))
