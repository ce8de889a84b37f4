"""The driver: a :class:`Solver` holds a case's :class:`~solver_fmu.assembly.Assembly`, its
:class:`~solver_fmu.state.FlowState`, its Δt policy (:func:`~solver_fmu.timestep.step_policy`)
and the steps built once per Δt (:func:`~solver_fmu.assembly.make_step`), and marches on the
storage grid; the recorded quantities are functions of the state (:mod:`solver_fmu.diagnostics`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from . import __version__, diagnostics
from .assembly import Assembly, Step, make_step
from .config import MotionKind, SolverConfig
from .errors import BlowUpError, StateError
from .state import FlowState
from .timestep import ADVECTIVE_LIMIT, amplification, step_policy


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


class Solver:
    """A steppable flow case. ``advance(t_next)`` marches to the last solver step at or before
    ``t_next`` (exactly to it when it is on the storage grid nT); ``diagnostics()`` evaluates the
    recorded quantities at the current state.

    Time steps: interval n of the storage grid (T = ``store_interval``) is crossed in k steps of
    T/k, k chosen at its start by the policy (:class:`~solver_fmu.timestep.TimeStepLadder`:
    adaptive, no ``dt``; :class:`~solver_fmu.timestep.FixedSteps`: ``dt`` given, or no
    ``store_interval``: T = Δt, k = 1)."""

    def __init__(
        self,
        config: SolverConfig,
        alpha_fn: Callable[[float], float] | None = None,
        initial_vorticity: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.assembly = asm = Assembly(config, alpha_fn)
        self.policy = step_policy(config, asm.r_body, lambda t: asm.motion.kinematics(t)[1])
        self.interval = self.policy.interval
        self.adaptive = self.policy.adaptive
        self.steps: dict[int, Step] = {}  # k → the step of Δt = T/k, built on first use
        self.k_history: list[int] = []  # k of every interval stepped
        self._k_of = -1  # the interval whose k is set
        self._speed: tuple[int, float] = (-1, 0.0)  # (step index, max(|u| + |v|)) last measured
        self.max_cfl = 0.0  # largest (|u| + |v|)Δt/Δx seen by check_health
        self._use(self.policy.k0)
        g = asm.grid
        omega = np.zeros((g.nx, g.ny)) if initial_vorticity is None else np.array(initial_vorticity, float)
        if omega.shape != (g.nx, g.ny):
            raise StateError(f"initial vorticity has shape {omega.shape}, expected {(g.nx, g.ny)}")
        n_points = 0 if asm.body is None else asm.body.n
        self.state = FlowState(0.0, omega, asm.streamfunction(omega), np.zeros((n_points, 2)))

    # -- the case (Assembly) ------------------------------------------------------------------
    grid = property(lambda self: self.assembly.grid)
    body = property(lambda self: self.assembly.body)
    motion = property(lambda self: self.assembly.motion)
    wake = property(lambda self: self.assembly.wake)
    gust = property(lambda self: self.assembly.gust)
    pivot = property(lambda self: self.assembly.pivot)
    nu = property(lambda self: self.assembly.nu)
    U = property(lambda self: self.assembly.U)
    sensor_fractions = property(lambda self: self.assembly.sensor_fractions)
    crop_x = property(lambda self: self.assembly.crop_x)
    crop_y = property(lambda self: self.assembly.crop_y)

    # -- the state (FlowState) ----------------------------------------------------------------
    t = property(lambda self: self.state.t)
    omega = property(lambda self: self.state.omega)
    psi = property(lambda self: self.state.psi)
    step_index = property(lambda self: self.state.step_index)

    @property
    def force_points(self) -> np.ndarray:
        """The surface point forces on the fluid at t (N, 2) (:meth:`Step.__call__`)."""
        return self.state.force_points

    @force_points.setter
    def force_points(self, value: np.ndarray) -> None:
        F = np.array(value, float)
        self.state = dataclasses.replace(self.state, force_points=F, force_sample=(self.t, F))

    # -- the Δt ladder ----------------------------------------------------------------------
    def _use(self, k: int) -> None:
        """Make Δt = T/k current (its step built on first use, then kept)."""
        if k not in self.steps:
            self.steps[k] = make_step(self.assembly, self.interval / k)
        self.k, self.current_step = k, self.steps[k]
        self.dt = self.current_step.dt

    def _begin_interval(self) -> None:
        """Choose k for interval n and record it."""
        if self.policy.adaptive:
            self._use(self.policy.choose(self.state.n * self.interval, self.flow_speed))
        self.k_history.append(self.k)
        self._k_of = self.state.n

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
        if self._k_of != self.state.n:
            self._begin_interval()
        return self.dt

    @property
    def schur_builds(self) -> int:
        return sum(st.schur.builds for st in self.steps.values())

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
        self.state = dataclasses.replace(self.state, omega=omega, psi=self.streamfunction(omega))
        self._speed = (-1, 0.0)
        if force_points is not None:
            self.force_points = force_points

    # -- marching ---------------------------------------------------------------------------
    def step(self) -> None:
        if self._k_of != self.state.n:
            self._begin_interval()
        s = self.state
        n, j = s.n, s.j + 1
        if j == self.k:  # the interval's end: exactly on the storage grid
            n, j = n + 1, 0
            t_next = n * self.interval
        else:
            t_next = n * self.interval + j * self.dt
        self.state = self.current_step(s, t_next, n, j)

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
            n = self.state.n
            if self._k_of != n:
                if t_next < n * self.interval + tol:
                    break  # at the interval's start: its k is chosen when it is stepped
                self._begin_interval()
            if n * self.interval + (self.state.j + 1) * self.dt > t_next + tol:
                break
            self.step()
        self.check_health()

    # -- operators and diagnostics of the current state ---------------------------------------
    def streamfunction(self, omega: np.ndarray) -> np.ndarray:
        return self.assembly.streamfunction(omega)

    def velocity(self, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.assembly.velocity(psi)

    def body_state(self, t: float) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float]]:
        return self.assembly.body_state(t)

    def body_force(self) -> np.ndarray:
        return diagnostics.body_force(self.assembly, self.state)

    def coefficients(self) -> tuple[float, float]:
        return diagnostics.coefficients(self.assembly, self.state)

    def pressure_field(self, velocity: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        return diagnostics.pressure_field(self.assembly, self.current_step, self.state, velocity)

    def surface_pressure(self, fractions: np.ndarray | None = None, distance: float | None = None) -> np.ndarray:
        return diagnostics.surface_pressure(self.assembly, self.current_step, self.state, fractions, distance)

    def traction_force(self, n_points: int | None = None,
                       distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        return diagnostics.traction_force(self.assembly, self.current_step, self.state, n_points, distance)

    def vorticity_crop(self) -> np.ndarray:
        return self.assembly.vorticity_crop(self.omega)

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
