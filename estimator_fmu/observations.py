"""Composable observation operators built from the decoder heads (paper Eq. (observation)).

* :func:`pressure` — h⁽¹⁾(ξ) = Ĉp, the pressure head (d = 11).
* :func:`masked_vorticity` — h⁽²⁾(ξ) = R_𝓜 ω̂(ξ), the vorticity decoder restricted by a
  binary mask 𝓜 over the (ny, nx) crop grid.
* :func:`slice_mask` — vertical slices at given x (all nodes of each grid column);
  :func:`column_vorticity` — h⁽²⁾ on such columns, decoding only their receptive field.
* :func:`shadow_mask` / :func:`piv_mask` — the PIV plane minus the body and its shadow, from
  the body outline, its angle α and the light-sheet direction.
* :func:`concat` — h = Concat(h⁽¹⁾, h⁽²⁾, …) with per-block noise variances
  (MISSION: 1e−4 pressure, 1e−1 vorticity); operators can be swapped online.

Geometry comes from the data, never from a formula here: the crop nodes ``x`` (nx,) and ``y``
(ny,), the body ``outline`` (n, 2) at the reference pose α = 0 and the ``pivot`` are those stored
with the training data (dataset → model card: the coordinates ``x``, ``y``, ``outline_x``,
``outline_y`` and the attribute ``body_pivot`` of the result schema). Nose-up α > 0 is a clockwise
rotation of the outline about the pivot. Masks are (ny, nx) = (len(y), len(x)).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from latentgust_contract.geometry import nearest_column

from .errors import ConfigError, ShapeError
from .models import Covariance, Observation
from .networks import LOADS_OUTPUTS


def crop_grid(x, y) -> tuple[np.ndarray, np.ndarray]:
    """The crop's node coordinates as given (checked: 1-D, finite, strictly increasing)."""
    out = []
    for name, v in (("x", x), ("y", y)):
        v = np.asarray(v, dtype=np.float64)
        if v.ndim != 1 or v.size < 2:
            raise ShapeError(name, v.shape, "(n,) node coordinates with n ≥ 2")
        if not (np.all(np.isfinite(v)) and np.all(np.diff(v) > 0)):
            raise ConfigError(name, "…", "finite, strictly increasing node coordinates")
        out.append(v)
    return out[0], out[1]


# ------------------------------------------------------------------------------- geometry
def body_outline(outline, alpha: float, pivot) -> np.ndarray:
    """The closed outline (n+1, 2) of the body at angle α (rad): the reference ``outline`` (n, 2)
    rotated clockwise (nose up) by α about ``pivot`` (2,)."""
    pts = np.asarray(outline, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
        raise ShapeError("outline", pts.shape, "(n, 2) points with n ≥ 3")
    px, py = (float(v) for v in np.asarray(pivot, dtype=np.float64).reshape(2))
    c, s = np.cos(alpha), np.sin(alpha)
    dx, dy = pts[:, 0] - px, pts[:, 1] - py
    rot = np.stack([px + dx * c + dy * s, py - dx * s + dy * c], axis=1)
    return np.vstack([rot, rot[:1]])


def _extent_along(poly: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For a closed convex polygon and query abscissae u (k,), the min/max ordinate of the
    polygon on the vertical line x = u (NaN where the line misses it)."""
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


def shadow_mask(x, y, outline, pivot, alpha: float, sheet: str | float = "above") -> np.ndarray:
    """Boolean (ny, nx) mask of nodes inside the body or in its shadow.

    ``sheet`` is where the light sheet comes from: ``"above"`` (light travels towards −y,
    the shadow lies beneath the body), ``"below"``, or the angle (rad) of the direction the
    light travels, measured from +x (``"above"`` = −π/2). A node is shadowed when the ray
    from it back towards the light source meets the body (taken as convex).
    """
    if sheet == "above":
        theta = -np.pi / 2
    elif sheet == "below":
        theta = np.pi / 2
    elif isinstance(sheet, (int, float)):
        theta = float(sheet)
    else:
        raise ConfigError("sheet", sheet, "'above', 'below' or a light direction in radians")
    x, y = crop_grid(x, y)
    X, Y = np.meshgrid(x, y)  # (ny, nx)
    # frame where the light travels along −v: v = −direction, u ⟂ v
    d = np.array([np.cos(theta), np.sin(theta)])
    v, u = -d, np.array([d[1], -d[0]])
    poly = body_outline(outline, alpha, pivot)
    pu, pv = poly @ u, poly @ v
    qu, qv = (X * u[0] + Y * u[1]).ravel(), (X * v[0] + Y * v[1]).ravel()
    vlo, vhi = _extent_along(np.stack([pu, pv], axis=1), qu)
    with np.errstate(invalid="ignore"):
        inside_or_shadow = np.isfinite(vhi) & (qv <= vhi)
    return inside_or_shadow.reshape(X.shape)


def body_mask(x, y, outline, pivot, alpha: float) -> np.ndarray:
    """Boolean (ny, nx) mask of nodes inside the body at angle α."""
    x, y = crop_grid(x, y)
    X, Y = np.meshgrid(x, y)
    ylo, yhi = _extent_along(body_outline(outline, alpha, pivot), X.ravel())
    with np.errstate(invalid="ignore"):
        inside = (Y.ravel() >= ylo) & (Y.ravel() <= yhi)
    return inside.reshape(X.shape)


def piv_mask(x, y, outline, pivot, alpha: float, sheet: str | float = "above") -> np.ndarray:
    """The PIV plane minus the body and its shadow (True = measured)."""
    return ~shadow_mask(x, y, outline, pivot, alpha, sheet)


def slice_mask(x, y, xs) -> np.ndarray:
    """Vertical slices: all nodes of the grid columns nearest to each x in ``xs``."""
    x, y = crop_grid(x, y)
    mask = np.zeros((y.size, x.size), dtype=bool)
    for xv in np.atleast_1d(xs):
        col = nearest_column(x, float(xv))  # the rule the solver FMU's omega_slice outputs use
        if col is None:
            raise ConfigError("vorticity slice x", float(xv), f"an x inside the crop nodes [{x[0]:g}, {x[-1]:g}]")
        mask[:, col] = True
    return mask


# ------------------------------------------------------------------------------ operators
def _torch_eval(module: nn.Module, E: np.ndarray, batch: int) -> np.ndarray:
    p = next(module.parameters())
    out = []
    with torch.no_grad():
        for i in range(0, E.shape[0], batch):
            xb = torch.as_tensor(np.ascontiguousarray(E[i:i + batch]), dtype=p.dtype, device=p.device)
            out.append(module(xb).reshape(xb.shape[0], -1).cpu().numpy())
    return np.concatenate(out).astype(E.dtype, copy=False)


def pressure(loads: nn.Sequential, variance: float = 1e-4) -> Observation:
    """h⁽¹⁾(ξ) = Ĉp (d = 11) from the loads head, noise variance 1e−4 (MISSION §3)."""
    cp = LOADS_OUTPUTS["cp"]

    def h(E):
        return _torch_eval(loads, E, 4096)[:, cp]

    return Observation(h, 11, variance, (("pressure", slice(0, 11)),))


def masked_vorticity(decoder: nn.Sequential, mask: np.ndarray, variance: float = 1e-1,
                     batch: int = 16, name: str = "vorticity", *,
                     field_shape: tuple[int, int]) -> Observation:
    """h⁽²⁾(ξ) = R_𝓜 ω̂(ξ): decoded vorticity at the True nodes of ``mask`` (row-major).
    ``field_shape`` is the decoder's (ny, nx) (a model's ``field_shape``)."""
    mask = np.asarray(mask, dtype=bool)
    field_shape = tuple(int(v) for v in field_shape)
    if mask.shape != field_shape:
        raise ShapeError("mask", mask.shape, f"{field_shape} = (ny, nx)")
    idx = np.flatnonzero(mask.ravel())
    if idx.size == 0:
        raise ConfigError("mask", "no True node", "at least one measured node")

    def h(E):
        return _torch_eval(decoder, E, batch)[:, idx]

    return Observation(h, int(idx.size), variance, ((name, slice(0, int(idx.size))),))


def column_vorticity(decoder: nn.Sequential, columns, variance: float = 1e-1, name: str = "vorticity", *,
                     field_shape: tuple[int, int]) -> Observation:
    """h⁽²⁾ on whole crop columns (the vertical slices): equal to :func:`masked_vorticity` on the
    mask of those columns — row-major over the mask, i.e. row by row, columns ascending — but the
    decoder runs only on each column's receptive field (:class:`estimator_fmu.columns.ColumnDecoder`)."""
    from .columns import ColumnDecoder

    cols = sorted({int(c) for c in np.atleast_1d(columns)})
    cd = ColumnDecoder(decoder, cols, field_shape)
    d = int(field_shape[0]) * len(cols)

    def h(E):
        return cd(np.ascontiguousarray(E)).reshape(E.shape[0], -1).cpu().numpy().astype(E.dtype, copy=False)

    return Observation(h, d, variance, ((name, slice(0, d)),))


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
