"""Integrating-factor half-explicit Runge–Kutta (IF-HERK) for the constrained vorticity system

    dω/dt = ν L ω + r(ω, t) + B F,      E u(ω) = u_body(t),

(Liska & Colonius 2016, scheme with c̃ = (0, 1/3, 1), ã₂₁ = 1/3, ã₃₁ = −1, ã₃₂ = 2,
b̃ = (0, 3/4, 1/4)). The viscous term is integrated exactly by the discrete heat kernel
H(τ) = e^{ντL}; each stage's surface force F_j is the Lagrange multiplier that makes the next
stage satisfy the no-slip constraint. The stepper only sees the callables of :class:`System`.

The surface forcing's vorticity B F lives on a small patch around the body (:class:`Compact`).
Its heat steps are taken on the patch, and the streamfunction of a stage that only adds it is
ψ(z + cH B F) = ψ(z) + c (G ∗ H)(B F), a convolution of a compact source: three full Poisson
solves per step instead of six (identical to round-off).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

C_STAGE = (0.0, 1.0 / 3.0, 1.0)


@dataclass
class Compact:
    """A node field that vanishes outside ``data`` placed at nodes (i0…, j0…)."""

    i0: int
    j0: int
    data: np.ndarray

    def add_to(self, field: np.ndarray, scale: float) -> np.ndarray:
        """field += scale · self (in place; the parts outside the grid are dropped)."""
        nx, ny = field.shape
        a0, b0 = max(self.i0, 0), max(self.j0, 0)
        a1, b1 = min(self.i0 + self.data.shape[0], nx), min(self.j0 + self.data.shape[1], ny)
        if a0 < a1 and b0 < b1:
            field[a0:a1, b0:b1] += scale * self.data[a0 - self.i0 : a1 - self.i0, b0 - self.j0 : b1 - self.j0]
        return field


@dataclass
class System:
    """What one IF-HERK step needs from the spatial discretisation."""

    heat: Callable[[np.ndarray, int], np.ndarray]  # heat(field, which) with which ∈ {1: Δt/3, 2: 2Δt/3}
    streamfunction: Callable[[np.ndarray], np.ndarray]
    rhs: Callable[[np.ndarray, np.ndarray, float], np.ndarray]  # explicit r(ω, ψ, t)
    # constrain(z, ψ_z, t, coeff, which) -> (F, B F): the multiplier that makes
    # z + coeff · H_which(B F) satisfy the constraint at t (which = 0: no heat step);
    # B F is None without a body
    constrain: Callable[[np.ndarray, np.ndarray, float, float, int], tuple[np.ndarray, Compact | None]]
    heat_compact: Callable[[Compact, int], Compact]  # H_which of a compact field (which ∈ {1, 2})
    streamfunction_compact: Callable[[Compact, int], np.ndarray]  # ψ(H_which b) on the grid (which ∈ {1, 2, 0})
    mask: Callable[[np.ndarray], np.ndarray]
    # end_of_step(z): called on the step's last field before its Poisson solve, may change it in
    # place (the far-wake buffer moves its outflow band into blobs there: no extra solve)
    end_of_step: Callable[[np.ndarray], None] | None = None


def _heated(sys: System, b: Compact | None, which: int) -> Compact | None:
    return sys.heat_compact(b, which) if b is not None and which else b


def _add_stage_force(sys: System, z: np.ndarray, psi_z: np.ndarray, b: Compact | None, hb: Compact | None,
                     coeff: float, which: int) -> tuple[np.ndarray, np.ndarray]:
    """(mask(z + coeff·hb), ψ of it) for hb = H_which b; ``z`` is overwritten."""
    if b is None:
        return sys.mask(z), psi_z
    y = sys.mask(hb.add_to(z, coeff))
    psi = psi_z + coeff * sys.streamfunction_compact(b, which)
    return y, psi


def if_herk_step(sys: System, y: np.ndarray, psi: np.ndarray, t: float, dt: float):
    """One step. Returns (ω_{n+1}, ψ_{n+1}, F): F = ¾F₂ + ¼F₃, the surface force of the step
    weighted as the scheme applies it (b̃ = (0, ¾, ¼): the step adds the impulse ¾Δt·H(2Δt/3)BF₂ +
    ¼Δt·BF₃). The last stage's multiplier F₃ alone is Δt-dependent even at a steady state:
    it only tops up the wall vorticity that the heat step damped in ¾F₂ (C_D of a fixed NACA 0012
    is 5 % low at Δt = 0.02 with F₃, 0.03 % off with the weighted force; docs/timestep.md)."""
    # stage 1
    r1 = sys.rhs(y, psi, t)
    h1_y = sys.heat(y, 1)
    h1_r1 = sys.heat(r1, 1)
    # stage 2 (t + Δt/3)
    t2 = t + dt / 3.0
    z = h1_y + (dt / 3.0) * h1_r1
    psi_z = sys.streamfunction(z)
    F1, b1 = sys.constrain(z, psi_z, t2, dt / 3.0, 1)
    h1_b1 = _heated(sys, b1, 1)
    y2, psi2 = _add_stage_force(sys, z, psi_z, b1, h1_b1, dt / 3.0, 1)
    r2 = sys.rhs(y2, psi2, t2)
    # stage 3 (t + Δt): heat of h1_y − Δt (h1_r1 + h1_b1) + 2Δt r2
    t3 = t + dt
    x = h1_y - dt * h1_r1 + 2.0 * dt * r2
    if h1_b1 is not None:
        h1_b1.add_to(x, -dt)
    z = sys.heat(x, 2)
    psi_z = sys.streamfunction(z)
    F2, b2 = sys.constrain(z, psi_z, t3, 2.0 * dt, 2)
    y3, psi3 = _add_stage_force(sys, z, psi_z, b2, _heated(sys, b2, 2), 2.0 * dt, 2)
    r3 = sys.rhs(y3, psi3, t3)
    # final combination (t + Δt): heat of h1_y + ¾Δt (r2 + b2), plus ¼Δt r3
    x = h1_y + 0.75 * dt * r2
    if b2 is not None:
        b2.add_to(x, 0.75 * dt)
    z = sys.heat(x, 2) + 0.25 * dt * r3
    if sys.end_of_step is not None:
        sys.end_of_step(z)
    psi_z = sys.streamfunction(z)
    F3, b3 = sys.constrain(z, psi_z, t3, 0.25 * dt, 0)
    y_new, psi_new = _add_stage_force(sys, z, psi_z, b3, b3, 0.25 * dt, 0)
    return y_new, psi_new, 0.75 * F2 + 0.25 * F3
