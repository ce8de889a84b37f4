"""Composable observation operators built from the decoder heads (paper Eq. (observation)).

* :func:`pressure` — h⁽¹⁾(ξ) = Ĉp, the pressure head (d = 11).
* :func:`masked_vorticity` — h⁽²⁾(ξ) = R_𝓜 ω̂(ξ), the vorticity decoder restricted by a
  binary mask 𝓜 over the 120 × 240 crop grid.
* :func:`slice_mask` — vertical slices at given x (all 120 points of each column).
* :func:`shadow_mask` / :func:`piv_mask` — the PIV plane minus the body and its shadow, from
  the NACA 0012 geometry, its angle α and the light-sheet direction.
* :func:`concat` — h = Concat(h⁽¹⁾, h⁽²⁾, …) with per-block noise variances
  (MISSION: 1e−4 pressure, 1e−1 vorticity); operators can be swapped online.

Geometry conventions (MISSION §1): chord 1, leading edge at the origin at α = 0, pitch about
the quarter chord (0.25, 0); nose-up α > 0 is a clockwise rotation. Crop grid:
x ∈ [−1.5, 3.3] (240 nodes), y ∈ [−1.2, 1.2] (120 nodes); fields are (ny, nx) = (120, 240).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .errors import ConfigError, ShapeError
from .models import Covariance, Observation
from .networks import FIELD_SHAPE, LOADS_OUTPUTS

X_RANGE, Y_RANGE = (-1.5, 3.3), (-1.2, 1.2)
PIVOT = (0.25, 0.0)


def crop_grid() -> tuple[np.ndarray, np.ndarray]:
    """Node coordinates x (240,), y (120,) of the recorded crop."""
    ny, nx = FIELD_SHAPE
    return np.linspace(*X_RANGE, nx), np.linspace(*Y_RANGE, ny)


# ------------------------------------------------------------------------------- geometry
def naca0012(alpha: float = 0.0, n: int = 201, pivot=PIVOT) -> np.ndarray:
    """Closed NACA 0012 outline (2n−1, 2), rotated nose-up by α (rad) about the pivot."""
    beta = np.linspace(0.0, np.pi, n)
    xc = 0.5 * (1 - np.cos(beta))  # cosine spacing
    yt = 0.6 * (0.2969 * np.sqrt(xc) - 0.1260 * xc - 0.3516 * xc**2 + 0.2843 * xc**3
                - 0.1036 * xc**4)  # closed trailing edge
    x = np.concatenate([xc[::-1], xc[1:]])
    y = np.concatenate([yt[::-1], -yt[1:]])
    px, py = pivot
    c, s = np.cos(alpha), np.sin(alpha)
    # clockwise rotation by α: nose (x < pivot) goes up for α > 0
    xr = px + (x - px) * c + (y - py) * s
    yr = py - (x - px) * s + (y - py) * c
    return np.stack([xr, yr], axis=1)


def _extent_along(poly: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a convex polygon and query abscissae u (k,), the min/max ordinate of the polygon
    on the vertical line x = u (NaN where the line misses it)."""
    a, b = poly[:-1], poly[1:]
    xa, xb = a[:, 0][None], b[:, 0][None]
    lo_x, hi_x = np.minimum(xa, xb), np.maximum(xa, xb)
    uu = u[:, None]
    hit = (uu >= lo_x) & (uu <= hi_x) & (hi_x > lo_x)
    with np.errstate(invalid="ignore", divide="ignore"):
        w = (uu - xa) / (xb - xa)
        yv = a[:, 1][None] + w * (b[:, 1] - a[:, 1])[None]
    ylo = np.where(hit, yv, np.inf).min(axis=1)
    yhi = np.where(hit, yv, -np.inf).max(axis=1)
    miss = ~hit.any(axis=1)
    ylo[miss], yhi[miss] = np.nan, np.nan
    return ylo, yhi


def shadow_mask(alpha: float, sheet: str | float = "above") -> np.ndarray:
    """Boolean (120, 240) mask of nodes inside the body or in its shadow.

    ``sheet`` is where the light sheet comes from: ``"above"`` (light travels towards −y,
    the shadow lies beneath the body), ``"below"``, or the angle (rad) of the direction the
    light travels, measured from +x (``"above"`` = −π/2). A node is shadowed when the ray
    from it back towards the light source meets the body (NACA 0012 at α is convex).
    """
    if sheet == "above":
        theta = -np.pi / 2
    elif sheet == "below":
        theta = np.pi / 2
    elif isinstance(sheet, (int, float)):
        theta = float(sheet)
    else:
        raise ConfigError("sheet", sheet, "'above', 'below' or a light direction in radians")
    x, y = crop_grid()
    X, Y = np.meshgrid(x, y)  # (ny, nx)
    # frame where the light travels along −v: v = −direction, u ⟂ v
    d = np.array([np.cos(theta), np.sin(theta)])
    v, u = -d, np.array([d[1], -d[0]])
    poly = naca0012(alpha)
    pu, pv = poly @ u, poly @ v
    qu, qv = (X * u[0] + Y * u[1]).ravel(), (X * v[0] + Y * v[1]).ravel()
    vlo, vhi = _extent_along(np.stack([pu, pv], axis=1), qu)
    with np.errstate(invalid="ignore"):
        inside_or_shadow = np.isfinite(vhi) & (qv <= vhi)
    return inside_or_shadow.reshape(X.shape)


def body_mask(alpha: float) -> np.ndarray:
    """Boolean (120, 240) mask of nodes inside the airfoil."""
    x, y = crop_grid()
    X, Y = np.meshgrid(x, y)
    ylo, yhi = _extent_along(naca0012(alpha), X.ravel())
    with np.errstate(invalid="ignore"):
        inside = (Y.ravel() >= ylo) & (Y.ravel() <= yhi)
    return inside.reshape(X.shape)


def piv_mask(alpha: float, sheet: str | float = "above") -> np.ndarray:
    """The PIV plane minus the body and its shadow (True = measured)."""
    return ~shadow_mask(alpha, sheet)


def slice_mask(xs) -> np.ndarray:
    """Vertical slices: all 120 nodes of the grid columns nearest to each x in ``xs``."""
    x, _ = crop_grid()
    mask = np.zeros(FIELD_SHAPE, dtype=bool)
    for xv in np.atleast_1d(xs):
        if not X_RANGE[0] <= xv <= X_RANGE[1]:
            raise ConfigError("xs", float(xv), f"x inside the crop {X_RANGE}")
        mask[:, int(np.argmin(np.abs(x - xv)))] = True
    return mask


# ------------------------------------------------------------------------------ operators
def _torch_eval(module: nn.Module, E: np.ndarray, batch: int) -> np.ndarray:
    p = next(module.parameters())
    out = []
    with torch.no_grad():
        for i in range(0, E.shape[0], batch):
            xb = torch.as_tensor(np.ascontiguousarray(E[i:i + batch]), dtype=p.dtype)
            out.append(module(xb).reshape(xb.shape[0], -1).cpu().numpy())
    return np.concatenate(out).astype(E.dtype, copy=False)


def pressure(loads: nn.Sequential, variance: float = 1e-4) -> Observation:
    """h⁽¹⁾(ξ) = Ĉp (d = 11) from the loads head, noise variance 1e−4 (MISSION §3)."""
    cp = LOADS_OUTPUTS["cp"]

    def h(E):
        return _torch_eval(loads, E, 4096)[:, cp]

    return Observation(h, 11, variance, (("pressure", slice(0, 11)),))


def masked_vorticity(decoder: nn.Sequential, mask: np.ndarray, variance: float = 1e-1,
                     batch: int = 16, name: str = "vorticity") -> Observation:
    """h⁽²⁾(ξ) = R_𝓜 ω̂(ξ): decoded vorticity at the True nodes of ``mask`` (row-major)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != FIELD_SHAPE:
        raise ShapeError("mask", mask.shape, f"{FIELD_SHAPE} = (ny, nx)")
    idx = np.flatnonzero(mask.ravel())
    if idx.size == 0:
        raise ConfigError("mask", "no True node", "at least one measured node")

    def h(E):
        return _torch_eval(decoder, E, batch)[:, idx]

    return Observation(h, int(idx.size), variance, ((name, slice(0, int(idx.size))),))


def concat(*observations: Observation) -> Observation:
    """h(ξ) = Concat(h⁽¹⁾(ξ), h⁽²⁾(ξ), …); Σ_y block-diagonal from the parts' Σ_y."""
    if not observations:
        raise ConfigError("observations", (), "at least one Observation")
    sizes = [o.d for o in observations]
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    blocks = []
    for o, off in zip(observations, offsets[:-1], strict=True):
        for name, sl in o.blocks:
            blocks.append((name, slice(int(off + sl.start), int(off + sl.stop))))
    if all(o.R.is_diagonal for o in observations):
        R = Covariance(np.concatenate([o.R.variances for o in observations]))
    else:
        from scipy.linalg import block_diag
        R = Covariance(block_diag(*[o.R.dense() for o in observations]))
    hs = [o.h for o in observations]

    def h(E):
        return np.concatenate([np.asarray(f(E)) for f in hs], axis=1)

    return Observation(h, int(offsets[-1]), R, tuple(blocks))
