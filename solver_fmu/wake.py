"""The far-wake buffer (issue 17 §1): vorticity that reaches the edge of the vorticity domain is
kept as coarse vortex blobs instead of being dropped.

Why: the velocity is that of an unbounded fluid (``lgf.FreeSpacePoisson``), so vorticity dropped at
the grid's edge is removed from the Biot–Savart sum, and its removal accelerates the fluid near the
body (a pitch-up's lift rises by 8 % when its starting vortex leaves x = 4; docs/wake.md).

What: every ``every`` steps the grid vorticity in the bands inside the outflow edge (x ≥ x_max −
``buffer``) and the lateral edges (|y − y_edge| ≤ ``lateral``) is moved into blobs: each node's
circulation ω Δx² becomes a blob at the node, and all blobs are merged per coarse cell and sign
(sum of Γ, Γ-weighted centroid: circulation and first moment of each sign kept exactly). Blobs move
with U∞ plus the velocity of all vorticity (blobs and grid) on a coarse lattice of spacing H =
``spacing`` (a multiple of Δx), and leave beyond x_max + ``length`` or ``margin`` outside the lateral edges.

How the grid sees them: the blobs' streamfunction ψ_b = G_H ∗ Γ_H (their circulation deposited
bilinearly on the coarse lattice, G_H the lattice Green's function there: a coarse far-wake level
in the spirit of the multi-resolution LGF of Dorschner, Yu, Mengaldo & Colonius 2020, which extends
the fast LGF of Liska & Colonius 2014, but with that level's vorticity carried by particles) is
interpolated (cubic) to the fine nodes and added to every streamfunction the solver forms: u = U∞ + ∇×(ψ + ψ_b)ẑ is
still discretely divergence-free, and the advection, the no-slip constraint and the diagnostics
see the far wake. The blobs move and the transfer happens on the step's final field before its
Poisson solve (``System.end_of_step``: no extra solve), and ψ_b is renewed there every step (the
blobs' motion enters as the smooth potential acceleration it is, not as a jump). Outside the
blobs ψ_b is harmonic; the pressure it implies (P_B = −∂φ_b/∂t = Σ_k V_k · u_k(x) for blob k moving with V_k,
the free-space solution of the blobs' own Lamb-vector source) is :meth:`WakeBuffer.pressure`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.fft as sfft
import scipy.sparse as sp

from .config import WakeConfig
from .grid import Grid
from .lgf import FreeSpacePoisson, _fast_even, circulant_embedding, lgf_table

#: Columns of a blob state array: x, y, Γ, V_x, V_y.
STATE_COLUMNS = 5


def _cubic_weights(f: np.ndarray) -> np.ndarray:
    """4-point Lagrange weights on nodes −1, 0, 1, 2 at fractions ``f`` ∈ [0, 1) (…, 4)."""
    return np.stack([-f * (f - 1) * (f - 2) / 6, (f + 1) * (f - 1) * (f - 2) / 2,
                     -(f + 1) * f * (f - 2) / 2, (f + 1) * f * (f - 1) / 6], axis=-1)


def _interpolation(n_fine: int, ratio: int, offset: int, n_coarse: int) -> sp.csr_matrix:
    """(n_fine × n_coarse) cubic interpolation from coarse nodes to fine node i = coarse ``offset``
    + i/ratio."""
    xi = offset + np.arange(n_fine) / ratio
    base = np.floor(xi + 1e-12).astype(int)
    w = _cubic_weights(xi - base)
    rows = np.repeat(np.arange(n_fine), 4)
    cols = (base[:, None] + np.arange(-1, 3)).ravel()
    return sp.csr_matrix((w.ravel(), (rows, cols)), shape=(n_fine, n_coarse))


def _restriction(n_fine: int, ratio: int, offset: int, n_coarse: int) -> sp.csr_matrix:
    """(n_coarse × n_fine) bilinear deposit of fine node i = coarse ``offset`` + i/ratio."""
    xi = offset + np.arange(n_fine) / ratio
    base = np.floor(xi + 1e-12).astype(int)
    f = xi - base
    rows = np.concatenate([base, base + 1])
    cols = np.concatenate([np.arange(n_fine)] * 2)
    return sp.csr_matrix((np.concatenate([1 - f, f]), (rows, cols)), shape=(n_coarse, n_fine))


class WakeBuffer:
    """The blobs of one solver and the coarse lattice that carries their velocity."""

    def __init__(self, cfg: WakeConfig, grid: Grid, freestream: tuple[float, float],
                 solve: Callable[[np.ndarray], np.ndarray] | None = None,
                 bands: tuple[float, float] | None = None) -> None:
        g = grid
        # the fine grid's free-space Poisson solve (the solver's own; the blend needs it)
        self._solve = solve if solve is not None else FreeSpacePoisson(g.nx, g.ny, g.h, interior=True).solve
        self.cfg, self.grid = cfg, g
        self.U = np.asarray(freestream, float)
        r = cfg.ratio(g.h)
        self.H = H = r * g.h
        x_max, y_max = g.x0 + (g.nx - 1) * g.h, g.y0 + (g.ny - 1) * g.h
        # lattice nodes X0 + I H; fine node (i, j) is coarse (kx + i/r, ky + j/r)
        self.kx = 2
        self.ky = 2 + math.ceil(cfg.margin / H)
        self.X0, self.Y0 = g.x0 - self.kx * H, g.y0 - self.ky * H
        self.NX = self.kx + math.ceil((x_max + cfg.length - g.x0) / H) + 3
        self.NY = 2 * self.ky + math.ceil((y_max - g.y0) / H) + 1
        # blobs live where the lattice can carry them (two nodes inside its edges)
        self.bounds = (self.X0 + 2 * H, self.X0 + (self.NX - 3) * H, self.Y0 + 2 * H, self.Y0 + (self.NY - 3) * H)
        # their circulation fades out over the last ``fade_length`` downstream (half the margin
        # laterally) so that leaving the lattice is no jump
        self._fade = (max(cfg.fade_length, H), max(0.5 * cfg.margin, H))
        self.pshape = (_fast_even(2 * self.NX - 1), _fast_even(2 * self.NY - 1))
        self.symbol = sfft.rfft2(circulant_embedding(lgf_table(self.NX, self.NY), self.pshape))
        self._Ix = _interpolation(g.nx, r, self.kx, self.NX)
        self._Iy = _interpolation(g.ny, r, self.ky, self.NY)
        self._Rx = _restriction(g.nx, r, self.kx, self.NX)
        self._Ry = _restriction(g.ny, r, self.ky, self.NY)
        # the coarse block the fine grid interpolates from
        self._cx = slice(self.kx - 1, self.kx + math.ceil((g.nx - 1) / r) + 3)
        self._cy = slice(self.ky - 1, self.ky + math.ceil((g.ny - 1) / r) + 3)
        self._Ix_sub = self._Ix[:, self._cx].toarray()
        self._Iy_sub = self._Iy[:, self._cy].toarray()
        xn, yn = g.xn, g.yn
        band, side = bands if bands is not None else (cfg.band(g.h), cfg.side_band(g.h))
        zone = (xn[:, None] >= x_max - band - 1e-9 * g.h) | np.zeros((1, g.ny), bool)
        if side > 0:
            zone |= (yn[None, :] <= g.y0 + side + 1e-9 * g.h) | (yn[None, :] >= y_max - side - 1e-9 * g.h)
        self.zone = zone  # (nx, ny): the nodes whose vorticity is moved into blobs
        self._zone_idx = np.flatnonzero(zone.ravel())
        gx, gy = np.meshgrid(xn, yn, indexing="ij")
        self._zone_xy = np.stack([gx.ravel()[self._zone_idx], gy.ravel()[self._zone_idx]], axis=1)
        cx, cy = self._coarse_coords(self._zone_xy)
        self._zone_key = (np.rint(cx).astype(np.int64) * self.NY + np.rint(cy).astype(np.int64)) * 2
        self._n_keys = 2 * self.NX * self.NY
        self.blobs = np.zeros((0, STATE_COLUMNS))
        self.steps = 0
        self.lost = 0.0  # circulation of blobs that left the lattice
        self.blend = np.zeros((g.nx, g.ny))  # what the transfers changed in ψ, relaxing to zero
        self.psi_blobs = np.zeros((g.nx, g.ny))  # the blobs' ψ on the fine nodes
        self.psi = np.zeros((g.nx, g.ny))  # ψ_b = psi_blobs + blend: what the solver adds

    # -- the coarse lattice -------------------------------------------------------------------
    def _coarse_coords(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (xy[:, 0] - self.X0) / self.H, (xy[:, 1] - self.Y0) / self.H

    def deposit(self, xy: np.ndarray, gamma: np.ndarray) -> np.ndarray:
        """Circulation per lattice node of blobs at ``xy`` (bilinear: Γ and its first moment kept)."""
        cx, cy = self._coarse_coords(xy)
        i, j = np.floor(cx).astype(int), np.floor(cy).astype(int)
        fx, fy = cx - i, cy - j
        out = np.zeros(self.NX * self.NY)
        for di, wx in ((0, 1 - fx), (1, fx)):
            for dj, wy in ((0, 1 - fy), (1, fy)):
                out += np.bincount((i + di) * self.NY + (j + dj), gamma * wx * wy, minlength=out.size)
        return out.reshape(self.NX, self.NY)

    def coarse_streamfunction(self, gamma_c: np.ndarray) -> np.ndarray:
        """ψ = G ∗ Γ on the lattice (G the unit-lattice Green's function of −L, G(0, 0) = 0)."""
        spec = sfft.rfft2(gamma_c, s=self.pshape)
        return sfft.irfft2(spec * self.symbol, s=self.pshape)[: self.NX, : self.NY]

    def fine_streamfunction(self, psi_c: np.ndarray) -> np.ndarray:
        """A lattice streamfunction interpolated (cubic, separable) to the fine nodes."""
        return self._Ix_sub @ psi_c[self._cx, self._cy] @ self._Iy_sub.T

    def _sample_velocity(self, psi_c: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """(u, v) = (∂ψ/∂y, −∂ψ/∂x) of a lattice ψ (central differences), bilinear at ``xy``."""
        dx, dy = np.gradient(psi_c, self.H)
        cx, cy = self._coarse_coords(xy)
        i, j = np.floor(cx).astype(int), np.floor(cy).astype(int)
        fx, fy = cx - i, cy - j
        out = np.zeros((len(xy), 2))
        for di, wx in ((0, 1 - fx), (1, fx)):
            for dj, wy in ((0, 1 - fy), (1, fy)):
                w = wx * wy
                out[:, 0] += w * dy[i + di, j + dj]
                out[:, 1] -= w * dx[i + di, j + dj]
        return out

    # -- the blobs ------------------------------------------------------------------------------
    def weights(self, xy: np.ndarray) -> np.ndarray:
        """Fading weight of blobs at ``xy``: 1 inside, smoothly to 0 at the lattice's edges."""
        x0, x1, y0, y1 = self.bounds
        lx, ly = self._fade
        a = np.clip((x1 - xy[:, 0]) / lx, 0.0, 1.0)
        b = np.clip(np.minimum(xy[:, 1] - y0, y1 - xy[:, 1]) / ly, 0.0, 1.0)
        return (a * a * (3 - 2 * a)) * (b * b * (3 - 2 * b))

    def strengths(self) -> np.ndarray:
        """The blobs' acting circulations Γ·w (w: :meth:`weights`)."""
        return self.blobs[:, 2] * self.weights(self.blobs[:, :2])

    @property
    def circulation(self) -> float:
        return float(self.blobs[:, 2].sum())

    def merge(self, blobs: np.ndarray) -> np.ndarray:
        """Blobs merged per nearest lattice node and sign: Σ Γ at the Γ-weighted centroid (so each
        sign's circulation and first moment are kept); velocities Γ-weighted too."""
        if len(blobs) == 0:
            return blobs
        cx, cy = self._coarse_coords(blobs[:, :2])
        key = (np.rint(cx).astype(np.int64) * self.NY + np.rint(cy).astype(np.int64)) * 2 + (blobs[:, 2] < 0)
        uniq, inv = np.unique(key, return_inverse=True)
        gam = np.bincount(inv, blobs[:, 2], minlength=len(uniq))
        keep = gam != 0.0
        out = np.empty((len(uniq), STATE_COLUMNS))
        out[:, 2] = gam
        safe = np.where(keep, gam, 1.0)
        for c in (0, 1, 3, 4):
            out[:, c] = np.bincount(inv, blobs[:, 2] * blobs[:, c], minlength=len(uniq)) / safe
        return out[keep]

    def transfer(self, omega: np.ndarray) -> float:
        """Move the zone's vorticity into blobs (``omega`` zeroed there, in place): the nodes'
        circulations summed per coarse cell and sign at their Γ-weighted centroid, then merged with
        the blobs already there; returns the circulation moved."""
        flat = omega.reshape(-1)
        gam = flat[self._zone_idx] * (self.grid.h * self.grid.h)
        flat[self._zone_idx] = 0.0
        key = self._zone_key + (gam < 0)
        n = self._n_keys
        total = np.bincount(key, gam, minlength=n)
        used = np.flatnonzero(total)
        if used.size == 0:
            return 0.0
        new = np.empty((used.size, STATE_COLUMNS))
        new[:, 2] = total[used]
        for c in (0, 1):
            new[:, c] = np.bincount(key, gam * self._zone_xy[:, c], minlength=n)[used] / new[:, 2]
        new[:, 3:] = self.U  # replaced by the lattice velocity (update_velocities)
        self.blobs = self.merge(np.concatenate([self.blobs, new])) if len(self.blobs) else new
        return float(new[:, 2].sum())

    def update_velocities(self, omega: np.ndarray) -> None:
        """V = U∞ + the velocity of all vorticity (blobs and the grid's, deposited on the lattice)."""
        if len(self.blobs) == 0:
            return
        g = self.grid
        grid_c = (self._Rx @ (self._Ry @ (omega * (g.h * g.h)).T).T)
        total = self.deposit(self.blobs[:, :2], self.strengths()) + grid_c
        self.blobs[:, 3:] = self.U + self._sample_velocity(self.coarse_streamfunction(total), self.blobs[:, :2])

    def _cull(self) -> None:
        """Drop the blobs whose weight has faded to zero (no jump: they no longer act)."""
        gone = self.weights(self.blobs[:, :2]) == 0.0
        if gone.any():
            self.lost += float(self.blobs[gone, 2].sum())
            self.blobs = self.blobs[~gone]

    def _blob_field(self) -> np.ndarray:
        if len(self.blobs) == 0:
            return np.zeros((self.grid.nx, self.grid.ny))
        return self.fine_streamfunction(self.coarse_streamfunction(self.deposit(self.blobs[:, :2], self.strengths())))

    def refresh(self) -> np.ndarray:
        """ψ_b = the blobs' ψ at their current positions (interpolated to the fine nodes) + the blend."""
        self.psi_blobs = self._blob_field()
        self.psi = self.psi_blobs + self.blend
        return self.psi

    def after_step(self, omega: np.ndarray, dt: float) -> bool:
        """Advance the blobs over a step of ``dt``; every ``every`` steps move the zone's vorticity
        (the step's final field, before its Poisson solve) into blobs (``omega`` changed in place:
        returns True) and renew their velocities. ψ_b is refreshed either way.

        A transfer leaves ψ unchanged: the removed vorticity's fine ψ less what its blobs (and the
        merge) add on the lattice — a near-field quadrupole of order (H/r)² — goes into ``blend``,
        which relaxes to zero over ``fade_time``. Without it the no-slip constraint would meet the
        small jump within one step and answer with a force spike (ΔC_L ≈ 0.1 in a steady state)."""
        self.steps += 1
        decay = math.exp(-dt / self.cfg.fade_time)
        if len(self.blobs):
            self.blobs[:, :2] += dt * self.blobs[:, 3:]
            self._cull()
        moved = self.steps % self.cfg.every == 0
        self.blend *= decay
        if moved:
            before = self._blob_field()
            removed = omega * self.zone
            self.transfer(omega)
            self.update_velocities(omega)
            self.psi_blobs = self._blob_field()
            self.blend += self._solve(removed) + before - self.psi_blobs
            self.psi = self.psi_blobs + self.blend
        else:
            self.refresh()
        return moved

    # -- state and diagnostics ------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """The far wake's state: the blobs (x, y, Γ, V_x, V_y) and the blend field."""
        return {"blobs": self.blobs.copy(), "blend": self.blend.copy()}

    def load(self, state: dict | np.ndarray) -> None:
        """Set the state (:meth:`state`, or a blob array alone: no blend)."""
        if isinstance(state, dict):
            blobs, blend = state["blobs"], state.get("blend")
        else:
            blobs, blend = state, None
        self.blobs = np.asarray(blobs, float).reshape(-1, STATE_COLUMNS).copy()
        g = self.grid
        self.blend = np.zeros((g.nx, g.ny)) if blend is None else np.array(blend, float).reshape(g.nx, g.ny)
        self._cull()
        self.refresh()

    def velocity(self, xy: np.ndarray) -> np.ndarray:
        """The blobs' velocity (point vortices) at points ``xy`` (…, 2): for checks away from them."""
        return self._point_sum(np.asarray(xy, float))[0]

    def pressure(self, xy: np.ndarray) -> np.ndarray:
        """P_B of the moving blobs at points ``xy`` (…, 2): −∂φ_b/∂t = Σ_k V_k · u_k(x), the
        pressure that balances the potential acceleration their motion causes (the free-space
        solution of their Lamb-vector source); to add to the grid's P_B away from the blobs."""
        return self._point_sum(np.asarray(xy, float))[1]

    def _point_sum(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        shape = xy.shape[:-1]
        p = xy.reshape(-1, 2)
        vel, pres = np.zeros((len(p), 2)), np.zeros(len(p))
        b = self.blobs
        gam = self.strengths() if len(b) else np.zeros(0)
        for s in range(0, len(b), 2048):
            c = b[s : s + 2048]
            rx = p[:, 0:1] - c[None, :, 0]
            ry = p[:, 1:2] - c[None, :, 1]
            k = gam[None, s : s + 2048] / (2 * np.pi * (rx * rx + ry * ry + (0.5 * self.H) ** 2))
            ux, uy = -k * ry, k * rx
            vel[:, 0] += ux.sum(axis=1)
            vel[:, 1] += uy.sum(axis=1)
            pres += (ux * c[None, :, 3] + uy * c[None, :, 4]).sum(axis=1)
        return vel.reshape(*shape, 2), pres.reshape(shape)
