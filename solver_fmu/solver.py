"""Assembly and driver: grid → body → motion → gust → system → run.

Formulation: inertial frame, body moving through a fixed grid. The vorticity domain and the
recorded crop are fixed in the inertial frame; the Schur complements of the no-slip constraint
are rebuilt (exactly, by a patch FFT) whenever the body has moved, and reused while it holds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import correlate1d

from . import __version__, diagnostics, kernels
from .bodies import PAPER_SENSORS, make_body
from .config import DeltaKind, MotionKind, SolverConfig
from .errors import BlowUpError, StateError
from .grid import Grid
from .gust import Gust
from .ib import MovingSchurSolver, patch_bounds
from .lgf import BoxPoisson, CompactPoisson, FreeSpacePoisson, heat_kernel_1d, kernel_table
from .motion import Motion, pose
from .stepper import Compact, System, if_herk_step
from .timestep import ADVECTIVE_LIMIT, TimeStepLadder, amplification, time_step
from .wake import WakeBuffer

#: Index into the kernel tables, ordered (Δt/3, 2Δt/3, 0), of the stepper's heat step ``which``
#: (1: Δt/3, 2: 2Δt/3, 0: none).
KERNEL_OF_STAGE = {1: 0, 2: 1, 0: 2}


@dataclass
class Diagnostics:
    t: float
    alpha: float
    alpha_dot: float
    cl: float
    cd: float
    cp: np.ndarray
    vorticity: np.ndarray  # crop, (ny, nx), rows y


@dataclass
class SimulationResult:
    config: SolverConfig
    t: np.ndarray
    alpha: np.ndarray
    alpha_dot: np.ndarray
    cl: np.ndarray
    cd: np.ndarray
    cp: np.ndarray
    vorticity: np.ndarray
    crop_x: np.ndarray
    crop_y: np.ndarray
    sensor_fractions: np.ndarray
    dt_solver: float
    dt_store: float
    version: str = __version__
    timings: dict = field(default_factory=dict)


@dataclass
class _StepSet:
    """What depends on Δt: the heat kernels of Δt/3 and 2Δt/3, the K_τ tables, the Schur solver
    of the no-slip constraint and the compact-source Poisson solver (built once per k)."""

    dt: float
    kernels1d: dict
    heat_taps: dict
    schur: MovingSchurSolver
    compact: CompactPoisson | None
    pose_alpha: float | None = None


class Solver:
    """A steppable flow case. ``advance(t_next)`` marches to the last solver step at or before
    ``t_next`` (exactly to it when it is on the storage grid nT); ``diagnostics()`` evaluates the
    recorded quantities at the current state.

    Time steps: interval n of the storage grid (T = ``store_interval``) is crossed in k steps of
    T/k, k chosen at its start by :class:`~solver_fmu.timestep.TimeStepLadder` (adaptive: no
    ``dt``), or fixed (``dt`` given, or no ``store_interval``: T = Δt, k = 1)."""

    def __init__(
        self,
        config: SolverConfig,
        alpha_fn: Callable[[float], float] | None = None,
        initial_vorticity: np.ndarray | None = None,
    ) -> None:
        self.config = cfg = config
        self.grid = g = Grid.covering(cfg.domain, cfg.dx)
        self.body = make_body(cfg.body, cfg.dx) if cfg.body is not None else None
        self.pivot = np.asarray(cfg.motion.pivot, float)
        self.motion = Motion(cfg.motion, alpha_fn)
        r_body = 0.0 if self.body is None else float(np.max(np.hypot(*(self.body.points - self.pivot).T)))
        self.nu = cfg.nu
        self.U = np.asarray(cfg.freestream, float)
        self.poisson = FreeSpacePoisson(g.nx, g.ny, g.h, interior=True)  # ω vanishes on the boundary ring
        # the far wake: vorticity past the domain's edge, as coarse blobs (solver_fmu.wake)
        self.wake = (WakeBuffer(cfg.wake, g, cfg.freestream, self.poisson.solve, cfg.wake_bands)
                     if cfg.wake is not None else None)
        self._pressure_poisson: FreeSpacePoisson | None = None
        self._r_body = r_body
        # the Δt ladder: interval T, k steps of T/k in interval n (t = nT + jT/k); without a
        # storage interval (or with a fixed dt) k is fixed
        self.adaptive = cfg.dt is None and cfg.store_interval is not None
        dt0 = time_step(cfg) if cfg.dt is None else cfg.dt
        self.interval = cfg.store_interval if cfg.store_interval is not None else dt0
        self._ladder = TimeStepLadder(cfg, r_body, lambda t: self.motion.kinematics(t)[1]) if self.adaptive else None
        self._n, self._j, self._k_of = 0, 0, -1  # interval, step in it, the interval whose k is set
        self.k = max(1, round(self.interval / dt0))
        self.k_history: list[int] = []  # k of every interval stepped
        self._sets: dict[int, _StepSet] = {}
        self._speed: tuple[int, float] = (-1, 0.0)  # (step index, max(|u| + |v|)) last measured
        self.gust = Gust(cfg.gust, g) if cfg.gust is not None else None
        fr = cfg.sensors if cfg.sensors is not None else PAPER_SENSORS
        self.sensor_fractions = np.asarray(fr if self.body is not None else (), float)
        if self.body is not None:
            self._sensor_pts0, self._sensor_nrm0 = self.body.at_arc(self.sensor_fractions)
        c0, c1, d0, d1 = cfg.crop
        self._crop_i = int(round((c0 - g.x0) / g.h))
        self._crop_j = int(round((d0 - g.y0) / g.h))
        self._crop_n = (int(round((c1 - c0) / g.h)), int(round((d1 - d0) / g.h)))
        self.crop_x = c0 + g.h * np.arange(self._crop_n[0])
        self.crop_y = d0 + g.h * np.arange(self._crop_n[1])
        self.t = 0.0
        self.step_index = 0
        self.max_cfl = 0.0  # largest (|u| + |v|)Δt/Δx seen by check_health
        self._delta = cfg.body.delta if cfg.body is not None else DeltaKind.SMOOTH3
        self._box = None
        if self.body is not None:
            # every pose's patch lies in the disc of radius r_body about the pivot
            lo, hi = self.pivot - r_body, self.pivot + r_body
            self._box = box = patch_bounds(g, np.array([lo, hi]), margin=6)
            # the same disc's cells carry the surface-pressure probes (≤ 3Δx outside the surface)
            self._pressure_box = (box[0], min(box[1], g.nx - 1), box[2], min(box[3], g.ny - 1))
        self._use(self.k)
        self._box_pressure_poisson: BoxPoisson | None = None
        # a pose change below this angle moves no surface point by more than 1e-9 Δx
        self._pose_tol = 1e-9 * g.h / max(r_body, g.h)
        self.omega = np.zeros((g.nx, g.ny)) if initial_vorticity is None else np.array(initial_vorticity, float)
        if self.omega.shape != (g.nx, g.ny):
            raise StateError(f"initial vorticity has shape {self.omega.shape}, expected {(g.nx, g.ny)}")
        self.psi = self.streamfunction(self.omega)
        self._force_points = np.zeros((0 if self.body is None else self.body.n, 2))  # on the fluid, at t
        self._force_sample: tuple[float, np.ndarray] | None = None  # (time, force) the next step extrapolates from
        self._system = System(self.heat, self.streamfunction, self.rhs, self.constrain, self.heat_compact,
                              self.streamfunction_compact, self.mask,
                              None if self.wake is None else self._wake_end_of_step)

    # -- the Δt ladder ----------------------------------------------------------------------
    def _use(self, k: int) -> None:
        """Make Δt = T/k current (its tables and factors built on first use, then cached)."""
        st = self._sets.get(k)
        if st is None:
            g = self.grid
            dt = self.interval / k
            a1, a2 = self.nu * dt / 3 / g.h**2, 2 * self.nu * dt / 3 / g.h**2
            k1d = {1: heat_kernel_1d(a1), 2: heat_kernel_1d(a2)}
            # the compiled heat loop's kernel halves (None: wider than it takes, correlate1d instead)
            taps = {which: tuple(float(v) for v in w[len(w) // 2 :]) if len(w) // 2 <= kernels.HEAT_REACH
                    else None for which, w in k1d.items()}
            # K_τ = h² G ∗ h_τ tables (τ = Δt/3, 2Δt/3, 0): the Schur complements and the
            # streamfunction of the surface forcing
            tables = [kernel_table(g.nx, g.ny, g.h, a) for a in (a1, a2, 0.0)]
            compact = CompactPoisson((g.nx, g.ny), self._box, tables) if self._box is not None else None
            st = self._sets[k] = _StepSet(dt, k1d, taps, MovingSchurSolver(g, tables, delta=self._delta), compact)
        self.k, self.dt, self._set = k, st.dt, st
        self._kernels1d, self._heat_taps, self._schur, self._compact = st.kernels1d, st.heat_taps, st.schur, st.compact

    def flow_speed(self) -> float:
        """max(|u| + |v|) over the cell centres (the one :meth:`check_health` found at this step,
        if it ran)."""
        if self._speed[0] == self.step_index:
            return self._speed[1]
        u, v = self.velocity(self.psi)
        uc, vc = self.grid.cell_velocity(u, v)
        self._speed = (self.step_index, float((np.abs(uc) + np.abs(vc)).max()))
        return self._speed[1]

    def first_time_step(self) -> float:
        """The Δt the current interval will be stepped with (chosen now from the current state, if
        not yet: a steady start relaxes its precursor at this step)."""
        if self._k_of != self._n:
            self._begin_interval()
        return self.dt

    def streamfunction(self, omega: np.ndarray) -> np.ndarray:
        """ψ of the grid vorticity ``omega`` (free space) plus that of the far wake's blobs."""
        psi = self.poisson.solve(omega)
        if self.wake is not None:
            psi += self.wake.psi
        return psi

    def _wake_end_of_step(self, z: np.ndarray) -> None:
        """The far wake at the step's end: blobs moved over Δt, every ``wake.every`` steps the
        outflow band of ``z`` moved into blobs (in place), ψ_b renewed for the final solve."""
        self.wake.after_step(z, self.dt)

    def set_state(self, omega: np.ndarray, force_points: np.ndarray | None = None,
                  wake: dict | np.ndarray | None = None) -> None:
        """Replace the vorticity (and the recorded surface forces, and the far wake's blobs:
        :meth:`solver_fmu.wake.WakeBuffer.state`) at the current time."""
        omega = np.array(omega, float)
        if omega.shape != self.omega.shape:
            raise StateError(f"vorticity has shape {omega.shape}, expected {self.omega.shape}")
        if wake is not None:
            if self.wake is None:
                raise StateError("a far-wake state was given to a solver without a wake buffer (config.wake None)")
            self.wake.load(wake)
        self.omega, self.psi = omega, self.streamfunction(omega)
        self._speed = (-1, 0.0)
        if force_points is not None:
            self.force_points = force_points

    @property
    def force_points(self) -> np.ndarray:
        """The surface point forces on the fluid at t (N, 2). A step's own force, its b̃-weighted
        multiplier F̄ = ¾F₂ + ¼F₃, is the force of the step's midpoint t + Δt/2 (F₂ and F₃ are the
        stage multipliers at t + Δt/3 and t + Δt); the force at t + Δt is extrapolated linearly
        from it and the previous step's (or from a force set at the step's start): second order,
        where F̄ itself lags by Δt/2 (docs/timestep.md)."""
        return self._force_points

    @force_points.setter
    def force_points(self, value: np.ndarray) -> None:
        self._force_points = np.array(value, float)
        self._force_sample = (self.t, self._force_points)

    def _begin_interval(self) -> None:
        """Choose k for interval n (adaptive) and record it."""
        if self._ladder is not None:
            self._use(self._ladder.k(self._n * self.interval, self.flow_speed()))
        self.k_history.append(self.k)
        self._k_of = self._n

    # -- pieces the stepper uses ------------------------------------------------------------
    def mask(self, w: np.ndarray) -> np.ndarray:
        w[0, :] = w[-1, :] = 0.0
        w[:, 0] = w[:, -1] = 0.0
        return w

    def _heat(self, w: np.ndarray, which: int) -> np.ndarray:
        """H_which w, the values beyond the array taken as zero."""
        taps = self._heat_taps[which]
        if taps is None:
            k = self._kernels1d[which]
            return correlate1d(correlate1d(w, k, axis=0, mode="constant"), k, axis=1, mode="constant")
        return kernels.heat(w, taps)

    def heat(self, w: np.ndarray, which: int) -> np.ndarray:
        return self.mask(self._heat(w, which))

    def heat_compact(self, b: Compact, which: int) -> Compact:
        """The heat step of a compact field, on its patch grown by the kernel's reach."""
        m = len(self._kernels1d[which]) // 2
        return Compact(b.i0 - m, b.j0 - m, self._heat(np.pad(b.data, m), which))

    def streamfunction_compact(self, b: Compact, which: int) -> np.ndarray:
        """ψ(H_which b) on the grid (which = 0: ψ(b)), by the compact-source convolution."""
        return self._compact.solve(KERNEL_OF_STAGE[which], b.i0, b.j0, b.data)

    def velocity(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.grid.velocity(psi, (self.U[0], self.U[1]))

    def rhs(self, w: np.ndarray, psi: np.ndarray, t: float) -> np.ndarray:
        r = kernels.advection(w, psi, float(self.U[0]), float(self.U[1]), self.grid.h, np.empty_like(w))
        if self.gust is not None:
            self.gust.add_vorticity_source(r, t)
        return r

    def body_state(self, t: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
        kin = self.motion.kinematics(t)
        pts, vel = pose(self.body.points, self.pivot, kin[0], kin[1])
        return pts, vel, kin

    @property
    def schur_builds(self) -> int:
        return sum(st.schur.builds for st in self._sets.values())

    def _schur_at(self, alpha: float, points: np.ndarray) -> MovingSchurSolver:
        st = self._set
        if st.pose_alpha is None or abs(alpha - st.pose_alpha) > self._pose_tol:
            st.schur.set_pose(points)
            st.pose_alpha = alpha
        return st.schur

    def constrain(self, z, psi_z, t, coeff, which):
        """Surface forces F that cancel the slip of ψ_z, and their vorticity B F on the pose's
        patch (the interpolation and the curl need only the patch)."""
        if self.body is None:
            return self.force_points, None
        pts, vel, kin = self.body_state(t)
        schur = self._schur_at(kin[0], pts)
        patch = schur.current
        (i0, j0), sub = patch.origin, patch.sub
        slip = vel - patch.point_velocity(psi_z[i0 : i0 + sub.nx, j0 : j0 + sub.ny], (self.U[0], self.U[1]))
        F = schur.solve(KERNEL_OF_STAGE[which], slip / coeff)
        return F, Compact(i0, j0, patch.vorticity_source(F))

    # -- marching ---------------------------------------------------------------------------
    def step(self) -> None:
        if self._k_of != self._n:
            self._begin_interval()
        w, psi, F = if_herk_step(self._system, self.omega, self.psi, self.t, self.dt)
        t_mid = self.t + 0.5 * self.dt  # where the step's weighted force F̄ belongs
        self.step_index += 1
        self._j += 1
        if self._j == self.k:  # the interval's end: exactly on the storage grid
            self._n, self._j = self._n + 1, 0
            self.t = self._n * self.interval
        else:
            self.t = self._n * self.interval + self._j * self.dt
        if self._force_sample is not None and F.size:
            t_a, f_a = self._force_sample
            F_t = F + (F - f_a) * ((self.t - t_mid) / (t_mid - t_a))
        else:
            F_t = F
        self.omega, self.psi, self._force_points = w, psi, F_t
        self._force_sample = (t_mid, F)


    def check_health(self) -> None:
        if not np.isfinite(self.omega).all():
            bad = np.argwhere(~np.isfinite(self.omega))[0]
            x, y = self.grid.xn[bad[0]], self.grid.yn[bad[1]]
            raise BlowUpError("non-finite vorticity", self.t, self.step_index, f"first at (x, y) = ({x:.3f}, {y:.3f})")
        u, v = self.velocity(self.psi)
        uc, vc = self.grid.cell_velocity(u, v)
        i, j = np.unravel_index(int(np.argmax(np.abs(uc) + np.abs(vc))), uc.shape)
        self._speed = (self.step_index, float(abs(uc[i, j]) + abs(vc[i, j])))  # for the next interval's k
        scale = self.dt / self.grid.h  # the step that brought the flow here
        cu, cv = float(uc[i, j]) * scale, float(vc[i, j]) * scale
        self.max_cfl = max(self.max_cfl, abs(cu) + abs(cv))
        if abs(cu) + abs(cv) > ADVECTIVE_LIMIT and amplification(cu, cv, self.nu * scale / self.grid.h) > 1.0 + 1e-9:
            x, y = self.grid.x0 + (i + 0.5) * self.grid.h, self.grid.y0 + (j + 0.5) * self.grid.h
            raise BlowUpError(f"advective CFL number (|u| + |v|)·Δt/Δx = {abs(cu) + abs(cv):.2f} is beyond the "
                              "stability limit of the explicit stages at this viscosity", self.t, self.step_index,
                              f"at (x, y) ≈ ({x:.3f}, {y:.3f}); lower cfl or dt")

    def advance(self, t_next: float) -> None:
        if t_next < self.t - 1e-12:
            raise StateError(f"advance(t_next = {t_next}) is behind the current time t = {self.t}")
        tol = 1e-9 * self.interval
        while True:
            if self._k_of != self._n:
                if t_next < self._n * self.interval + tol:
                    break  # at the interval's start: its k is chosen when it is stepped
                self._begin_interval()
            if self._n * self.interval + (self._j + 1) * self.dt > t_next + tol:
                break
            self.step()
        self.check_health()

    # -- diagnostics (solver_fmu.diagnostics) -------------------------------------------------
    def body_force(self) -> np.ndarray:
        return diagnostics.body_force(self)

    def coefficients(self) -> tuple[float, float]:
        return diagnostics.coefficients(self)

    def pressure_field(self, velocity: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        return diagnostics.pressure_field(self, velocity)

    def surface_pressure(self, fractions: np.ndarray | None = None, distance: float | None = None) -> np.ndarray:
        return diagnostics.surface_pressure(self, fractions, distance)

    def traction_force(self, n_points: int | None = None,
                       distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        return diagnostics.traction_force(self, n_points, distance)

    def vorticity_crop(self) -> np.ndarray:
        i, j = self._crop_i, self._crop_j
        nx, ny = self._crop_n
        return self.omega[i : i + nx, j : j + ny].T.copy()

    def diagnostics(self) -> Diagnostics:
        alpha, alpha_dot, _ = self.motion.kinematics(self.t)
        cl, cd = self.coefficients()
        return Diagnostics(self.t, alpha, alpha_dot, cl, cd, self.surface_pressure(), self.vorticity_crop())

    def velocity_field(self) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) on the faces of the full grid."""
        return self.velocity(self.psi)

    def set_alpha_target(self, t_next: float, alpha_next: float) -> None:
        """External (FMU) input: α reaches ``alpha_next`` at ``t_next``, linearly from now."""
        self.motion.set_target(self.t, t_next, alpha_next)

    @property
    def is_external(self) -> bool:
        return self.config.motion.kind is MotionKind.EXTERNAL


def __getattr__(name: str) -> object:
    """``solver_fmu.solver.simulate``: the old import path of :func:`solver_fmu.run.simulate`
    (``run`` imports this module, never the reverse at import time)."""
    if name == "simulate":
        from .run import simulate

        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
