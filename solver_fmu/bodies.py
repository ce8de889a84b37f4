"""Body geometry: closed counter-clockwise contours resampled at a uniform arc spacing tied to
Δx, with outward normals, area and centroid (reference pose α = 0)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import BodyConfig, BodyKind


@dataclass(frozen=True)
class Body:
    """Reference pose of a rigid body. ``points`` (N, 2) run counter-clockwise starting at the
    trailing edge (NACA/ellipse: the +x end), going over the upper side first; ``ds`` the arc
    length each point represents; ``normals`` outward."""

    kind: BodyKind
    points: np.ndarray
    normals: np.ndarray
    ds: np.ndarray
    perimeter: float
    area: float
    centroid: np.ndarray
    _arc: np.ndarray  # dense contour for sensor placement: (K, 2) points, (K,) arc length
    _arc_s: np.ndarray

    @property
    def n(self) -> int:
        return len(self.points)

    def at_arc(self, fractions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points and outward normals at arc-length fractions (0 = trailing edge, going over the
        upper side; 0.5 = leading edge for a symmetric airfoil)."""
        s = np.mod(np.asarray(fractions, float), 1.0) * self.perimeter
        x = np.interp(s, self._arc_s, self._arc[:, 0])
        y = np.interp(s, self._arc_s, self._arc[:, 1])
        eps = 1e-4 * self.perimeter
        xp = np.interp(np.mod(s + eps, self.perimeter), self._arc_s, self._arc[:, 0])
        yp = np.interp(np.mod(s + eps, self.perimeter), self._arc_s, self._arc[:, 1])
        xm = np.interp(np.mod(s - eps, self.perimeter), self._arc_s, self._arc[:, 0])
        ym = np.interp(np.mod(s - eps, self.perimeter), self._arc_s, self._arc[:, 1])
        tx, ty = xp - xm, yp - ym
        norm = np.hypot(tx, ty)
        normals = np.stack([ty / norm, -tx / norm], axis=1)
        return np.stack([x, y], axis=1), normals


def naca_thickness(x: np.ndarray, t: float = 0.12) -> np.ndarray:
    """Half-thickness of a NACA 00tt section (chord 1)."""
    return 5 * t * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4)


def _dense_contour(cfg: BodyConfig, k: int = 8000) -> np.ndarray:
    c = np.asarray(cfg.center)
    if cfg.kind is BodyKind.NACA0012:
        beta = np.linspace(0.0, np.pi, k // 2)
        x = 0.5 * (1 + np.cos(beta))  # 1 → 0 (upper side, TE → LE)
        yu = naca_thickness(x, 0.12)
        upper = np.stack([x, yu], axis=1)
        lower = np.stack([x[::-1], -yu[::-1]], axis=1)[1:]  # LE → TE
        te_mid = np.array([[1.0, 0.0]])  # start at the TE midpoint: s = P/2 is the LE exactly
        pts = np.vstack([te_mid, upper, lower]) * cfg.size
        return pts + c
    theta = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    if cfg.kind is BodyKind.CIRCLE:
        a = b = 0.5 * cfg.size
    else:  # ellipse / flat plate: major axis along x
        a, b = 0.5 * cfg.size, 0.5 * cfg.size * cfg.thickness
    return np.stack([a * np.cos(theta), b * np.sin(theta)], axis=1) + c


def make_body(cfg: BodyConfig, dx: float) -> Body:
    dense = _dense_contour(cfg)
    closed = np.vstack([dense, dense[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    arc_s = np.concatenate([[0.0], np.cumsum(seg)])
    perimeter = float(arc_s[-1])
    n = max(8, int(round(perimeter / (cfg.spacing_factor * dx))))
    s = (np.arange(n) + 0.5) * perimeter / n  # points at element centres
    x = np.interp(s, arc_s, closed[:, 0])
    y = np.interp(s, arc_s, closed[:, 1])
    points = np.stack([x, y], axis=1)
    # outward normals from the resampled polygon (central differences along the contour)
    tang = np.roll(points, -1, axis=0) - np.roll(points, 1, axis=0)
    tang /= np.hypot(*tang.T)[:, None]
    normals = np.stack([tang[:, 1], -tang[:, 0]], axis=1)
    xs, ys = closed[:-1, 0], closed[:-1, 1]
    cross = xs * np.roll(ys, -1) - np.roll(xs, -1) * ys
    area = 0.5 * cross.sum()
    cx = ((xs + np.roll(xs, -1)) * cross).sum() / (6 * area)
    cy = ((ys + np.roll(ys, -1)) * cross).sum() / (6 * area)
    return Body(
        kind=cfg.kind,
        points=points,
        normals=normals,
        ds=np.full(n, perimeter / n),
        perimeter=perimeter,
        area=float(area),
        centroid=np.array([cx, cy]),
        _arc=closed,
        _arc_s=arc_s,
    )


#: The paper's 11 sensors: evenly spaced along the surface, sensor 6 at the leading edge,
#: 1–5 on the upper (suction) side from near the TE to near the LE, 7–11 back along the lower.
PAPER_SENSORS = tuple((k - 0.5) / 11 for k in range(1, 12))
