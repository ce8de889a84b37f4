"""Gaussian body-force gust, fixed in the inertial frame (MISSION §1):

    F(x, y, t) = (D_x, D_y)/(π^{3/2} σ_x σ_y σ_t) exp[−(x−x₀)²/σ_x² − (y−y₀)²/σ_y² − (t−t₀)²/σ_t²]

(ρ = U∞ = c = 1). The force is sampled on the faces; its vorticity source is its discrete curl,
so the injected circulation is zero to round-off."""

from __future__ import annotations

import math

import numpy as np

from .config import GustConfig
from .grid import Grid


class Gust:
    def __init__(self, cfg: GustConfig, grid: Grid) -> None:
        self.cfg = cfg
        amp = 1.0 / (math.pi**1.5 * cfg.sigma_x * cfg.sigma_y * cfg.sigma_t)
        xu, yu = grid.u_coords()
        xv, yv = grid.v_coords()

        def shape(x: np.ndarray, y: np.ndarray) -> np.ndarray:
            return amp * np.exp(-((x - cfg.x0) ** 2) / cfg.sigma_x**2 - (y - cfg.y0) ** 2 / cfg.sigma_y**2)

        self._fu = cfg.Dx * shape(xu, yu)
        self._fv = cfg.Dy * shape(xv, yv)
        self._source = grid.curl(self._fu, self._fv)
        nz = np.argwhere(np.abs(self._source) > 1e-14 * np.abs(self._source).max())
        (self._i0, self._j0), (self._i1, self._j1) = nz.min(axis=0), nz.max(axis=0) + 1
        self._local = self._source[self._i0 : self._i1, self._j0 : self._j1].copy()
        self._divergence = grid.divergence(self._fu, self._fv)  # ∇·F at the cell centres, t = t₀

    def time_factor(self, t: float) -> float:
        s = (t - self.cfg.t0) / self.cfg.sigma_t
        return math.exp(-s * s) if abs(s) < 8.0 else 0.0

    def add_vorticity_source(self, r: np.ndarray, t: float) -> None:
        f = self.time_factor(t)
        if f:
            r[self._i0 : self._i1, self._j0 : self._j1] += f * self._local

    def force(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        f = self.time_factor(t)
        return f * self._fu, f * self._fv

    def add_force_divergence(self, s: np.ndarray, t: float) -> None:
        """s += ∇·F(t) at the cell centres (the gust's part of the pressure source)."""
        f = self.time_factor(t)
        if f:
            s += f * self._divergence
