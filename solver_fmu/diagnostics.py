"""Recorded quantities of a flow state: the force on the body and its coefficients, the
pressure (Bernoulli) field, the surface pressure Cp at the sensors and the traction check.

Functions of the case's :class:`~solver_fmu.assembly.Assembly` ``asm``, a
:class:`~solver_fmu.state.FlowState` ``state`` and, where the body's forcing is spread onto the
grid, the :class:`~solver_fmu.assembly.Step` ``step`` whose patch operator holds the pose (the
:class:`~solver_fmu.solver.Solver` methods of the same names pass its current ones).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

from . import kernels
from .assembly import Assembly, Step
from .motion import rotation
from .state import FlowState


def body_force(asm: Assembly, state: FlowState) -> np.ndarray:
    """Force on the body (inertial axes): −Σ F_k plus the rate of change of the momentum of
    the rigidly moving fluid inside the body, A(Ω̇ ẑ × r_c − Ω² r_c)."""
    if asm.body is None:
        return np.zeros(2)
    alpha, alpha_dot, alpha_ddot = asm.motion.kinematics(state.t)
    omega, omega_dot = -alpha_dot, -alpha_ddot
    r_c = rotation(-alpha) @ (asm.body.centroid - asm.pivot)
    internal = asm.body.area * (omega_dot * np.array([-r_c[1], r_c[0]]) - omega**2 * r_c)
    return -state.force_points.sum(axis=0) + internal


def coefficients(asm: Assembly, state: FlowState) -> tuple[float, float]:
    F = body_force(asm, state)
    speed = float(np.hypot(*asm.U)) or 1.0  # fluid at rest: unit reference speed along x
    e_d = asm.U / speed if asm.U.any() else np.array([1.0, 0.0])
    e_l = np.array([-e_d[1], e_d[0]])
    q = 0.5 * speed**2 * asm.config.body.size
    return float(F @ e_l / q), float(F @ e_d / q)


def pressure_field(asm: Assembly, step: Step, state: FlowState,
                   velocity: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """P_B − P_B∞ at cell centres (P_B = p + |u|²/2): ∇²P_B = ∇·(−ω×u + f_IB + F_gust).
    ``velocity``: the current face velocity, if the caller already has it."""
    return asm.pressure_poisson().solve(-pressure_source(asm, step, state, velocity))


def pressure_near(asm: Assembly, step: Step, state: FlowState, cells: np.ndarray,
                   velocity: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, int, int]:
    """(P_B − P_B∞ on a block of cells, its first cell's indices) covering the fractional
    cell indices ``cells`` (…, 2) for bilinear probing: the body's box when they fit in it
    (:meth:`Assembly.box_pressure_poisson`), else the whole field."""
    if asm.body is not None:
        i0, i1, j0, j1 = asm.pressure_box
        ci, cj = cells[..., 0], cells[..., 1]
        if ci.min() >= i0 and ci.max() <= i1 - 1 and cj.min() >= j0 and cj.max() <= j1 - 1:
            return asm.box_pressure_poisson().solve(-pressure_source(asm, step, state, velocity)), i0, j0
    return pressure_field(asm, step, state, velocity), 0, 0


def pressure_source(asm: Assembly, step: Step, state: FlowState,
                    velocity: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """∇·(−ω×u + f_IB + F_gust) at cell centres: the Lamb vector's part in one compiled pass,
    the forcing's on the pose's patch, the gust's from its tabulated divergence."""
    g = asm.grid
    u, v = velocity if velocity is not None else asm.velocity(state.psi)
    src = kernels.lamb_divergence(state.omega, u, v, g.h, np.empty((g.nx - 1, g.ny - 1)))
    if asm.body is not None:
        patch = step.patch_at(state.t)  # the forcing lives on the pose's patch
        fu, fv = patch.cp.regularize(state.force_points)
        (i0, j0), sub = patch.origin, patch.sub
        # its faces padded by one: the divergence reaches the cells either side of them
        pu, pv = np.zeros((sub.nx + 2, sub.ny + 1)), np.zeros((sub.nx + 1, sub.ny + 2))
        pu[1:-1, 1:-1], pv[1:-1, 1:-1] = fu, fv
        d = g.divergence(pu, pv)  # on the cells (i0 − 1 …, j0 − 1 …)
        a0, b0 = max(i0 - 1, 0), max(j0 - 1, 0)
        a1, b1 = min(i0 - 1 + d.shape[0], g.nx - 1), min(j0 - 1 + d.shape[1], g.ny - 1)
        src[a0:a1, b0:b1] += d[a0 - i0 + 1 : a1 - i0 + 1, b0 - j0 + 1 : b1 - j0 + 1]
    if asm.gust is not None:
        asm.gust.add_force_divergence(src, state.t)
    return src


def surface_pressure(asm: Assembly, step: Step, state: FlowState, fractions: np.ndarray | None = None,
                     distance: float | None = None) -> np.ndarray:
    """Cp at arc-length fractions (default: the sensors), Cp = (2(P_B − P_B∞) + |U∞|² − |u|²)/|U∞|².

    Probed along the outward normal: at ``distance`` if given, otherwise extrapolated linearly
    to the wall from probes at 2Δx and 3Δx (outside the delta function's smearing; the linear
    term carries the ∂p/∂n = u_t²/R curvature gradient, large at the leading edge)."""
    if asm.body is None:
        return np.zeros(0)
    g = asm.grid
    fr = asm.sensor_fractions if fractions is None else np.asarray(fractions, float)
    p0, n0 = (asm.sensor_points0, asm.sensor_normals0) if fractions is None else asm.body.at_arc(fr)
    R = rotation(-asm.motion.kinematics(state.t)[0])
    base, normals = (p0 - asm.pivot) @ R.T + asm.pivot, n0 @ R.T
    u, v = asm.velocity(state.psi)
    depths = (distance,) if distance is not None else (2.0 * g.h, 3.0 * g.h)
    nodes = np.stack([(base + d * normals - (g.x0, g.y0)) / g.h for d in depths])  # fractional node indices
    P, ci0, cj0 = pressure_near(asm, step, state, nodes - 0.5, (u, v))
    speed2 = float(asm.U @ asm.U) or 1.0

    def probe(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
        pb = map_coordinates(P, (ix - 0.5 - ci0, iy - 0.5 - cj0), order=1)
        if asm.wake is not None:  # the far wake's blobs: their pressure −∂φ_b/∂t (solver_fmu.wake)
            pb = pb + asm.wake.pressure(np.stack([g.x0 + ix * g.h, g.y0 + iy * g.h], axis=-1))
        uu = map_coordinates(u, (ix, iy - 0.5), order=1)
        vv = map_coordinates(v, (ix - 0.5, iy), order=1)
        return (2 * pb + speed2 - (uu**2 + vv**2)) / speed2

    cp = [probe(q[:, 0], q[:, 1]) for q in nodes]
    return cp[0] if distance is not None else 3.0 * cp[0] - 2.0 * cp[1]


def traction_force(asm: Assembly, step: Step, state: FlowState, n_points: int | None = None,
                   distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(pressure force, viscous force) on the body, integrated from the surface pressure and
    the wall shear μ(ω_w − 2Ω)(ẑ × n) at ``n_points`` evenly spaced surface points; ω_w is
    extrapolated linearly from probes 2Δx and 3Δx outside the surface. An independent check
    of the forcing-based force :func:`body_force`."""
    g = asm.grid
    n = n_points or 4 * asm.body.n
    fr = (np.arange(n) + 0.5) / n
    ds = asm.body.perimeter / n
    cp = surface_pressure(asm, step, state, fr, distance)
    p0, n0 = asm.body.at_arc(fr)
    alpha, alpha_dot, _ = asm.motion.kinematics(state.t)
    R = rotation(-alpha)
    normals = n0 @ R.T
    base = (p0 - asm.pivot) @ R.T + asm.pivot
    speed2 = float(asm.U @ asm.U) or 1.0
    f_pressure = -(0.5 * speed2 * cp[:, None] * normals).sum(axis=0) * ds
    w = []
    for d in (2.0 * g.h, 3.0 * g.h):
        q = base + d * normals
        w.append(map_coordinates(state.omega, ((q[:, 0] - g.x0) / g.h, (q[:, 1] - g.y0) / g.h), order=1))
    omega_wall = 3.0 * w[0] - 2.0 * w[1]
    tangent = np.stack([-normals[:, 1], normals[:, 0]], axis=1)  # ẑ × n
    f_viscous = (asm.nu * (omega_wall - 2.0 * (-alpha_dot))[:, None] * tangent).sum(axis=0) * ds
    return f_pressure, f_viscous
