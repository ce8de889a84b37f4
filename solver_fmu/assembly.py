"""Assembly: grid → body → motion → gust → far wake → the operators of one flow case, built once
(:class:`Assembly`), and the step of one Δt built once from it (:func:`make_step`).

Formulation: inertial frame, body moving through a fixed grid. The vorticity domain and the
recorded crop are fixed in the inertial frame; the Schur complements of the no-slip constraint
are rebuilt (exactly, by a patch FFT) whenever the body has moved, and reused while it holds.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from scipy.ndimage import correlate1d

from . import kernels
from .bodies import PAPER_SENSORS, make_body
from .config import DeltaKind, SolverConfig
from .grid import Grid
from .gust import Gust
from .ib import MovingSchurSolver, PatchOperator, patch_bounds
from .lgf import BoxPoisson, CompactPoisson, FreeSpacePoisson, heat_kernel_1d, kernel_table
from .motion import Motion, pose
from .state import FlowState
from .stepper import Compact, System, if_herk_step
from .wake import WakeBuffer

#: Index into the kernel tables, ordered (Δt/3, 2Δt/3, 0), of the stepper's heat step ``which``
#: (1: Δt/3, 2: 2Δt/3, 0: none).
KERNEL_OF_STAGE = {1: 0, 2: 1, 0: 2}


class Assembly:
    """What a flow case needs at every Δt: the grid, the body and its motion, the gust, the
    free-space Poisson solver, the far-wake buffer, the sensors and the recorded crop; the
    pressure Poisson solvers are built on first use (:meth:`pressure_poisson`)."""

    def __init__(self, config: SolverConfig, alpha_fn: Callable[[float], float] | None = None) -> None:
        self.config = cfg = config
        self.grid = g = Grid.covering(cfg.domain, cfg.dx)
        self.body = make_body(cfg.body, cfg.dx) if cfg.body is not None else None
        self.pivot = np.asarray(cfg.motion.pivot, float)
        self.motion = Motion(cfg.motion, alpha_fn)
        self.r_body = 0.0 if self.body is None else float(np.max(np.hypot(*(self.body.points - self.pivot).T)))
        self.nu = cfg.nu
        self.U = np.asarray(cfg.freestream, float)
        self.poisson = FreeSpacePoisson(g.nx, g.ny, g.h, interior=True)  # ω vanishes on the boundary ring
        # the far wake: vorticity past the domain's edge, as coarse blobs (solver_fmu.wake)
        self.wake = (WakeBuffer(cfg.wake, g, cfg.freestream, self.poisson.solve, cfg.wake_bands)
                     if cfg.wake is not None else None)
        self.gust = Gust(cfg.gust, g) if cfg.gust is not None else None
        fr = cfg.sensors if cfg.sensors is not None else PAPER_SENSORS
        self.sensor_fractions = np.asarray(fr if self.body is not None else (), float)
        self.sensor_points0 = self.sensor_normals0 = None  # the sensors at α = 0
        if self.body is not None:
            self.sensor_points0, self.sensor_normals0 = self.body.at_arc(self.sensor_fractions)
        c0, c1, d0, d1 = cfg.crop
        self.crop_origin = (int(round((c0 - g.x0) / g.h)), int(round((d0 - g.y0) / g.h)))
        self.crop_shape = (int(round((c1 - c0) / g.h)), int(round((d1 - d0) / g.h)))  # (nx, ny)
        self.crop_x = c0 + g.h * np.arange(self.crop_shape[0])
        self.crop_y = d0 + g.h * np.arange(self.crop_shape[1])
        self.delta = cfg.body.delta if cfg.body is not None else DeltaKind.SMOOTH3
        self.box = self.pressure_box = None
        if self.body is not None:
            # every pose's patch lies in the disc of radius r_body about the pivot
            lo, hi = self.pivot - self.r_body, self.pivot + self.r_body
            self.box = box = patch_bounds(g, np.array([lo, hi]), margin=6)
            # the same disc's cells carry the surface-pressure probes (≤ 3Δx outside the surface)
            self.pressure_box = (box[0], min(box[1], g.nx - 1), box[2], min(box[3], g.ny - 1))
        # a pose change below this angle moves no surface point by more than 1e-9 Δx
        self.pose_tol = 1e-9 * g.h / max(self.r_body, g.h)
        self.pressure_solver: FreeSpacePoisson | None = None  # built by pressure_poisson()
        self.box_pressure_solver: BoxPoisson | None = None  # built by box_pressure_poisson()

    # -- operators of every step ----------------------------------------------------------
    def streamfunction(self, omega: np.ndarray) -> np.ndarray:
        """ψ of the grid vorticity ``omega`` (free space) plus that of the far wake's blobs."""
        psi = self.poisson.solve(omega)
        if self.wake is not None:
            psi += self.wake.psi
        return psi

    def velocity(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) on the faces of the full grid."""
        return self.grid.velocity(psi, (self.U[0], self.U[1]))

    def rhs(self, w: np.ndarray, psi: np.ndarray, t: float) -> np.ndarray:
        r = kernels.advection(w, psi, float(self.U[0]), float(self.U[1]), self.grid.h, np.empty_like(w))
        if self.gust is not None:
            self.gust.add_vorticity_source(r, t)
        return r

    @staticmethod
    def mask(w: np.ndarray) -> np.ndarray:
        w[0, :] = w[-1, :] = 0.0
        w[:, 0] = w[:, -1] = 0.0
        return w

    def body_state(self, t: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
        """(surface points, their velocities, (α, α̇, α̈)) at ``t``."""
        kin = self.motion.kinematics(t)
        pts, vel = pose(self.body.points, self.pivot, kin[0], kin[1])
        return pts, vel, kin

    def vorticity_crop(self, omega: np.ndarray) -> np.ndarray:
        """The recorded window of ``omega``, (ny, nx) with rows y."""
        (i, j), (nx, ny) = self.crop_origin, self.crop_shape
        return omega[i : i + nx, j : j + ny].T.copy()

    # -- built on first use ----------------------------------------------------------------
    def pressure_poisson(self) -> FreeSpacePoisson:
        """The free-space Poisson solver on the cells (the pressure field)."""
        if self.pressure_solver is None:
            g = self.grid
            self.pressure_solver = FreeSpacePoisson(g.nx - 1, g.ny - 1, g.h)
        return self.pressure_solver

    def box_pressure_poisson(self) -> BoxPoisson:
        """The pressure Poisson solver evaluated on the body's box only (:attr:`pressure_box`)."""
        if self.box_pressure_solver is None:
            g = self.grid
            self.box_pressure_solver = BoxPoisson((g.nx - 1, g.ny - 1), self.pressure_box, g.h)
        return self.box_pressure_solver


class Step:
    """One IF-HERK step of Δt = ``dt`` (:func:`make_step`): the heat kernels of Δt/3 and 2Δt/3,
    the K_τ tables, the Schur solver of the no-slip constraint and the compact-source Poisson
    solver, built once; calling it advances a :class:`FlowState` to ``t_next``."""

    def __init__(self, asm: Assembly, dt: float) -> None:
        self.asm, self.dt = asm, dt
        g = asm.grid
        a1, a2 = asm.nu * dt / 3 / g.h**2, 2 * asm.nu * dt / 3 / g.h**2
        self.kernels1d = {1: heat_kernel_1d(a1), 2: heat_kernel_1d(a2)}
        # the compiled heat loop's kernel halves (None: wider than it takes, correlate1d instead)
        self.heat_taps = {which: tuple(float(v) for v in w[len(w) // 2 :]) if len(w) // 2 <= kernels.HEAT_REACH
                          else None for which, w in self.kernels1d.items()}
        # K_τ = h² G ∗ h_τ tables (τ = Δt/3, 2Δt/3, 0): the Schur complements and the
        # streamfunction of the surface forcing
        tables = [kernel_table(g.nx, g.ny, g.h, a) for a in (a1, a2, 0.0)]
        self.compact = CompactPoisson((g.nx, g.ny), asm.box, tables) if asm.box is not None else None
        self.schur = MovingSchurSolver(g, tables, delta=asm.delta)
        self.pose_alpha: float | None = None  # α of the pose the Schur solver holds
        wake = asm.wake
        self.system = System(self.heat, asm.streamfunction, asm.rhs, self.constrain, self.heat_compact,
                             self.streamfunction_compact, asm.mask,
                             None if wake is None else (lambda z: wake.after_step(z, dt)))

    def _heat(self, w: np.ndarray, which: int) -> np.ndarray:
        """H_which w, the values beyond the array taken as zero."""
        taps = self.heat_taps[which]
        if taps is None:
            k = self.kernels1d[which]
            return correlate1d(correlate1d(w, k, axis=0, mode="constant"), k, axis=1, mode="constant")
        return kernels.heat(w, taps)

    def heat(self, w: np.ndarray, which: int) -> np.ndarray:
        return self.asm.mask(self._heat(w, which))

    def heat_compact(self, b: Compact, which: int) -> Compact:
        """The heat step of a compact field, on its patch grown by the kernel's reach."""
        m = len(self.kernels1d[which]) // 2
        return Compact(b.i0 - m, b.j0 - m, self._heat(np.pad(b.data, m), which))

    def streamfunction_compact(self, b: Compact, which: int) -> np.ndarray:
        """ψ(H_which b) on the grid (which = 0: ψ(b)), by the compact-source convolution."""
        return self.compact.solve(KERNEL_OF_STAGE[which], b.i0, b.j0, b.data)

    def schur_at(self, alpha: float, points: np.ndarray) -> MovingSchurSolver:
        """The Schur solver posed at α (its pose renewed only when α moved beyond the tolerance)."""
        if self.pose_alpha is None or abs(alpha - self.pose_alpha) > self.asm.pose_tol:
            self.schur.set_pose(points)
            self.pose_alpha = alpha
        return self.schur

    def patch_at(self, t: float) -> PatchOperator:
        """The forcing's patch operator of the pose at ``t``."""
        pts, _, kin = self.asm.body_state(t)
        return self.schur_at(kin[0], pts).current

    def constrain(self, z, psi_z, t, coeff, which):
        """Surface forces F that cancel the slip of ψ_z, and their vorticity B F on the pose's
        patch (the interpolation and the curl need only the patch)."""
        asm = self.asm
        if asm.body is None:
            return np.zeros((0, 2)), None
        pts, vel, kin = asm.body_state(t)
        schur = self.schur_at(kin[0], pts)
        patch = schur.current
        (i0, j0), sub = patch.origin, patch.sub
        slip = vel - patch.point_velocity(psi_z[i0 : i0 + sub.nx, j0 : j0 + sub.ny], (asm.U[0], asm.U[1]))
        F = schur.solve(KERNEL_OF_STAGE[which], slip / coeff)
        return F, Compact(i0, j0, patch.vorticity_source(F))

    def __call__(self, state: FlowState, t_next: float, n: int, j: int) -> FlowState:
        """The state one step later, at ``t_next`` (= t + Δt, given exactly on the storage grid:
        step ``j`` of interval ``n``). The step's weighted force F̄ belongs to its midpoint
        t + Δt/2; the force at ``t_next`` is extrapolated linearly from it and the previous
        sample: second order, where F̄ itself lags by Δt/2 (docs/timestep.md)."""
        w, psi, F = if_herk_step(self.system, state.omega, state.psi, state.t, self.dt)
        t_mid = state.t + 0.5 * self.dt
        if state.force_sample is not None and F.size:
            t_a, f_a = state.force_sample
            F_t = F + (F - f_a) * ((t_next - t_mid) / (t_mid - t_a))
        else:
            F_t = F
        return dataclasses.replace(state, t=t_next, omega=w, psi=psi, force_points=F_t, force_sample=(t_mid, F),
                                   step_index=state.step_index + 1, n=n, j=j)


def make_step(asm: Assembly, dt: float) -> Step:
    """The step of Δt = ``dt`` for the case ``asm`` describes, built once:
    ``step(state, t_next, n, j) -> state``."""
    return Step(asm, dt)
