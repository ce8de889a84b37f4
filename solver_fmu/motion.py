"""Pitch kinematics α(t), α̇(t), α̈(t) (nose-up positive) and the rigid-body pose they imply.

A nose-up pitch turns the body clockwise: its counter-clockwise rotation angle is θ = −α and
its angular velocity Ω = −α̇ (ẑ out of the plane).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from scipy.interpolate import CubicSpline

from .config import MotionConfig, MotionKind
from .errors import ConfigError, StateError


def _logcosh(x: float) -> float:
    ax = abs(x)
    return ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0)


class Motion:
    """α(t) and its derivatives. ``EXTERNAL`` motion is piecewise linear between the values set
    by :meth:`set_target` at communication points (the FMU input)."""

    def __init__(self, cfg: MotionConfig, alpha_fn: Callable[[float], float] | None = None) -> None:
        self.cfg = cfg
        self._fn = alpha_fn
        self._spline = None
        if cfg.kind is MotionKind.TABLE:
            self._spline = CubicSpline(cfg.table_t, cfg.table_alpha, bc_type="not-a-knot")
        self._ext = (0.0, cfg.alpha0, math.inf, cfg.alpha0)  # (t_a, α_a, t_b, α_b)

    # -- external input -------------------------------------------------------------------
    def set_target(self, t_now: float, t_next: float, alpha_next: float) -> None:
        if self.cfg.kind is not MotionKind.EXTERNAL:
            raise StateError(f"set_target needs motion.kind='external', not {self.cfg.kind.value!r}")
        if not math.isfinite(alpha_next) or abs(alpha_next) > math.pi / 2:
            raise ConfigError("alpha input", alpha_next, "a finite angle with |α| ≤ π/2 rad")
        if t_next <= t_now:
            raise StateError(f"set_target: t_next = {t_next} must exceed t_now = {t_now}")
        alpha_now = self.alpha(t_now)
        rate = (alpha_next - alpha_now) / (t_next - t_now)
        if abs(rate) > self.cfg.alpha_rate_bound * (1 + 1e-9):
            raise ConfigError("alpha input rate", rate,
                              f"|α̇| ≤ alpha_rate_bound = {self.cfg.alpha_rate_bound} rad per unit time")
        self._ext = (t_now, alpha_now, t_next, alpha_next)

    # -- kinematics -----------------------------------------------------------------------
    def alpha(self, t: float) -> float:
        return self.kinematics(t)[0]

    def kinematics(self, t: float) -> tuple[float, float, float]:
        """(α, α̇, α̈) at time t."""
        c = self.cfg
        if self._fn is not None:
            h = 1e-4
            a0, ap, am = self._fn(t), self._fn(t + h), self._fn(t - h)
            return a0, (ap - am) / (2 * h), (ap - 2 * a0 + am) / h**2
        if c.kind is MotionKind.FIXED:
            return c.alpha0, 0.0, 0.0
        if c.kind is MotionKind.RAMP:
            rate = math.copysign(c.alpha_rate_nominal, c.delta_alpha)  # nose-down ramps: α̇₀ < 0
            dur = c.delta_alpha / rate if c.delta_alpha else 0.0
            a, s1, s2 = c.a_s, c.a_s * (t - c.t_ramp), c.a_s * (t - c.t_ramp - dur)
            alpha = c.alpha0 + rate / (2 * a) * (_logcosh(s1) - _logcosh(s2)) + 0.5 * c.delta_alpha
            dalpha = 0.5 * rate * (math.tanh(s1) - math.tanh(s2))
            ddalpha = 0.5 * rate * a * (1.0 / math.cosh(min(abs(s1), 300)) ** 2
                                        - 1.0 / math.cosh(min(abs(s2), 300)) ** 2)
            return alpha, dalpha, ddalpha
        if c.kind is MotionKind.TABLE:
            tt = min(max(t, c.table_t[0]), c.table_t[-1])
            inside = c.table_t[0] <= t <= c.table_t[-1]
            return (float(self._spline(tt)), float(self._spline(tt, 1)) if inside else 0.0,
                    float(self._spline(tt, 2)) if inside else 0.0)
        t_a, a_a, t_b, a_b = self._ext
        if not math.isfinite(t_b):
            return a_a, 0.0, 0.0
        s = min(max((t - t_a) / (t_b - t_a), 0.0), 1.0)
        return a_a + s * (a_b - a_a), (a_b - a_a) / (t_b - t_a), 0.0


def rotation(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def pose(points0: np.ndarray, pivot: np.ndarray, alpha: float, alpha_dot: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of body points at pitch (α, α̇) about ``pivot``."""
    r0 = points0 - pivot
    r = r0 @ rotation(-alpha).T
    omega = -alpha_dot
    vel = omega * np.stack([-r[:, 1], r[:, 0]], axis=1)
    return r + pivot, vel
