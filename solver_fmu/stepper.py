"""Integrating-factor half-explicit Runge–Kutta (IF-HERK) for the constrained vorticity system

    dω/dt = ν L ω + r(ω, t) + B F,      E u(ω) = u_body(t),

(Liska & Colonius 2016, scheme with c̃ = (0, 1/3, 1), ã₂₁ = 1/3, ã₃₁ = −1, ã₃₂ = 2,
b̃ = (0, 3/4, 1/4)). The viscous term is integrated exactly by the discrete heat kernel
H(τ) = e^{ντL}; each stage's surface force F_j is the Lagrange multiplier that makes the next
stage satisfy the no-slip constraint. The stepper only sees the callables of :class:`System`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

C_STAGE = (0.0, 1.0 / 3.0, 1.0)


@dataclass
class System:
    """What one IF-HERK step needs from the spatial discretisation."""

    heat: Callable[[np.ndarray, int], np.ndarray]  # heat(field, which) with which ∈ {1: Δt/3, 2: 2Δt/3}
    streamfunction: Callable[[np.ndarray], np.ndarray]
    rhs: Callable[[np.ndarray, np.ndarray, float], np.ndarray]  # explicit r(ω, ψ, t)
    # constrain(z, ψ_z, t, coeff, which) -> (F, source B F): the multiplier that makes
    # z + coeff · H_which(B F) satisfy the constraint at t (which = 0: no heat step)
    constrain: Callable[[np.ndarray, np.ndarray, float, float, int], tuple[np.ndarray, np.ndarray]]
    mask: Callable[[np.ndarray], np.ndarray]


def if_herk_step(sys: System, y: np.ndarray, psi: np.ndarray, t: float, dt: float):
    """One step. Returns (ω_{n+1}, ψ_{n+1}, F_final)."""
    # stage 1
    r1 = sys.rhs(y, psi, t)
    h1_y = sys.heat(y, 1)
    h1_r1 = sys.heat(r1, 1)
    # stage 2 (t + Δt/3)
    t2 = t + dt / 3.0
    z = h1_y + (dt / 3.0) * h1_r1
    F1, b1 = sys.constrain(z, sys.streamfunction(z), t2, dt / 3.0, 1)
    h1_b1 = sys.heat(b1, 1)
    y2 = sys.mask(z + (dt / 3.0) * h1_b1)
    psi2 = sys.streamfunction(y2)
    r2 = sys.rhs(y2, psi2, t2)
    # stage 3 (t + Δt)
    t3 = t + dt
    z = sys.heat(h1_y - dt * (h1_r1 + h1_b1) + 2.0 * dt * r2, 2)
    F2, b2 = sys.constrain(z, sys.streamfunction(z), t3, 2.0 * dt, 2)
    y3 = sys.mask(z + 2.0 * dt * sys.heat(b2, 2))
    psi3 = sys.streamfunction(y3)
    r3 = sys.rhs(y3, psi3, t3)
    # final combination (t + Δt)
    z = sys.heat(h1_y + 0.75 * dt * (r2 + b2), 2) + 0.25 * dt * r3
    F3, b3 = sys.constrain(z, sys.streamfunction(z), t3, 0.25 * dt, 0)
    y_new = sys.mask(z + 0.25 * dt * b3)
    return y_new, sys.streamfunction(y_new), F3
