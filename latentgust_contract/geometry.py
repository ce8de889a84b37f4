"""Geometry rules both sides of FMI apply to the same data, defined once here.

* :func:`nearest_column` — the crop column a vertical slice at x reads (the solver FMU's
  ``omega_slice`` outputs and the estimator's slice operator both use it).
* :func:`naca0012_outline` — the solver's default body (``solver_fmu.bodies.make_body(BodyConfig(),
  dx).points``: NACA 0012, chord 1, leading edge at the origin, points at the element centres,
  counter-clockwise from the trailing edge), for model cards whose data did not store an outline.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

#: solver_fmu.config.BodyConfig defaults: surface-point spacing / Δx, and the dense contour's size
SPACING_FACTOR = 1.4
DENSE_POINTS = 8000


def nearest_column(x: Sequence[float], xv: float) -> int | None:
    """Index of the crop node nearest to ``xv`` (the first of a tie); None outside [x[0], x[-1]]."""
    x = [float(v) for v in x]
    if not x or not x[0] <= float(xv) <= x[-1]:
        return None
    return min(range(len(x)), key=lambda i: abs(x[i] - float(xv)))


def _naca_half_thickness(x: float, t: float = 0.12) -> float:
    return 5 * t * (0.2969 * math.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4)


def _interp(s: float, xp: list[float], fp: list[float]) -> float:
    i = min(max(bisect.bisect_right(xp, s) - 1, 0), len(xp) - 2)
    w = (s - xp[i]) / (xp[i + 1] - xp[i]) if xp[i + 1] != xp[i] else 0.0
    return fp[i] + w * (fp[i + 1] - fp[i])


def naca0012_outline(dx: float) -> tuple[tuple[float, float], ...]:
    """The solver's default body's surface points at grid spacing ``dx`` (reference pose α = 0)."""
    if not (isinstance(dx, float | int) and math.isfinite(dx) and dx > 0):
        raise ValueError(f"dx = {dx!r}: expected a positive grid spacing")
    k = DENSE_POINTS // 2
    beta = [math.pi * i / (k - 1) for i in range(k)]
    xs = [0.5 * (1 + math.cos(b)) for b in beta]  # 1 → 0: upper side, TE → LE
    upper = [(x, _naca_half_thickness(x)) for x in xs]
    lower = [(x, -y) for x, y in reversed(upper)][1:]  # LE → TE
    closed = [(1.0, 0.0), *upper, *lower, (1.0, 0.0)]
    arc = [0.0]
    for (x0, y0), (x1, y1) in zip(closed, closed[1:], strict=False):
        arc.append(arc[-1] + math.hypot(x1 - x0, y1 - y0))
    perimeter = arc[-1]
    n = max(8, int(round(perimeter / (SPACING_FACTOR * dx))))
    cx, cy = [p[0] for p in closed], [p[1] for p in closed]
    out = []
    for i in range(n):
        s = (i + 0.5) * perimeter / n
        out.append((_interp(s, arc, cx), _interp(s, arc, cy)))
    return tuple(out)
