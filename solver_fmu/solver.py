"""Assembly and driver: grid → body → motion → gust → system → run.

Formulation: inertial frame, body moving through a fixed grid. The vorticity domain and the
recorded crop are fixed in the inertial frame; the Schur complements of the no-slip constraint
are rebuilt (exactly, by a patch FFT) whenever the body has moved, and reused while it holds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import correlate1d, map_coordinates

from . import __version__, kernels
from .bodies import PAPER_SENSORS, make_body
from .config import DeltaKind, MotionKind, SolverConfig
from .errors import BlowUpError, StateError
from .grid import Grid
from .gust import Gust
from .ib import MovingSchurSolver, patch_bounds
from .lgf import BoxPoisson, CompactPoisson, FreeSpacePoisson, heat_kernel_1d, kernel_table
from .motion import Motion, pose, rotation
from .stepper import Compact, System, if_herk_step

#: The explicit part of IF-HERK has the stability polynomial R(z) = 1 + z + z²/2 + z³/6 (that of
#: classical RK3: the tableau is third order), stable on the imaginary axis for |z| ≤ √3; the
#: eigenvalues of the discrete advection are bounded by (|u| + |v|)/Δx.
ADVECTIVE_LIMIT = math.sqrt(3.0)


#: Index into the kernel tables, ordered (Δt/3, 2Δt/3, 0), of the stepper's heat step ``which``
#: (1: Δt/3, 2: 2Δt/3, 0: none).
KERNEL_OF_STAGE = {1: 0, 2: 1, 0: 2}


def amplification(u: float, v: float, a: float, n: int = 64) -> float:
    """Largest von Neumann amplification factor of one IF-HERK step for advection–diffusion with
    frozen velocity (u, v)·Δt/Δx and a = νΔt/Δx²: max over lattice wavenumbers of
    e^{−a·4(sin²(θ_x/2) + sin²(θ_y/2))}·|R(i(u sin θ_x + v sin θ_y))| (the integrating factor
    applies the exact heat kernel over the whole step)."""
    th = np.linspace(0.0, np.pi, n)
    tx, ty = np.meshgrid(th, np.concatenate([-th[:0:-1], th]), indexing="ij")
    y = u * np.sin(tx) + v * np.sin(ty)
    z = 1j * y
    r = np.abs(1 + z + z * z / 2 + z**3 / 6)
    damp = np.exp(-4 * a * (np.sin(tx / 2) ** 2 + np.sin(ty / 2) ** 2))
    return float((r * damp).max())


#: Upper envelope factor of the measured peak gust-induced speed over the jet estimate below
#: (fixed NACA 0012, Re = 100, Δx = 0.02, σ ∈ [0.05, 0.2], |D| ∈ [2, 2.83]: measured/estimate
#: 0.88–1.23; README "Time step").
GUST_JET_FACTOR = 1.25


def gust_speed(cfg: SolverConfig) -> float:
    """Bound on the peak speed the gust induces. The linear (Stokes) response of a Gaussian
    impulse peaks below half its impulse density |D|/(πσ_xσ_y); a strong gust is limited well
    below that because the accelerated fluid leaves the forcing region during the pulse: the
    momentum flux u²·2σ balances the impulse rate |D|/(√π σ_t), u ≈ (|D|/(2√π σ σ_t))^{1/2}."""
    g = cfg.gust
    if g is None:
        return 0.0
    d = math.hypot(g.Dx, g.Dy)
    sigma = math.sqrt(g.sigma_x * g.sigma_y)
    linear = 0.5 * d / (math.pi * g.sigma_x * g.sigma_y)
    jet = GUST_JET_FACTOR * math.sqrt(d / (2 * math.sqrt(math.pi) * sigma * g.sigma_t))
    return min(linear, jet)


def auto_time_step(cfg: SolverConfig, r_body: float) -> float:
    """Δt = min(Fo·Re·Δx², cfl·Δx/U_ref) (MISSION §7) with U_ref = |U∞| + max|α̇|·r_body + the
    bound on the gust-induced speed: the paper's gusts drive velocities of up to ~15 U∞. With
    U_ref ≥ |u|, cfl ≤ 1 keeps (|u| + |v|)Δt/Δx ≤ √2 below the limit √3."""
    u_ref = max(math.hypot(*cfg.freestream) + cfg.motion.max_rate() * r_body + gust_speed(cfg), 1e-12)
    return min(cfg.fourier * cfg.reynolds * cfg.dx**2, cfg.cfl * cfg.dx / u_ref)


def body_radius(cfg: SolverConfig) -> float:
    """Largest distance of a surface point from the pivot (0 without a body)."""
    if cfg.body is None:
        return 0.0
    body = make_body(cfg.body, cfg.dx)
    return float(np.max(np.hypot(*(body.points - np.asarray(cfg.motion.pivot)).T)))


def time_step(cfg: SolverConfig) -> float:
    """The solver step a case will use: ``cfg.dt`` or the CFL/Fourier rule."""
    return cfg.dt if cfg.dt is not None else auto_time_step(cfg, body_radius(cfg))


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
    ``t_next``; ``diagnostics()`` evaluates the recorded quantities at the current state."""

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
        self.dt = cfg.dt if cfg.dt is not None else auto_time_step(cfg, r_body)
        self.nu = cfg.nu
        self.U = np.asarray(cfg.freestream, float)
        self.poisson = FreeSpacePoisson(g.nx, g.ny, g.h, interior=True)  # ω vanishes on the boundary ring
        self._pressure_poisson: FreeSpacePoisson | None = None
        a1, a2 = self.nu * self.dt / 3 / g.h**2, 2 * self.nu * self.dt / 3 / g.h**2
        self._kernels1d = {1: heat_kernel_1d(a1), 2: heat_kernel_1d(a2)}
        # the compiled heat loop's kernel halves (None: wider than it takes, correlate1d instead)
        self._heat_taps = {which: tuple(float(v) for v in k[len(k) // 2 :]) if len(k) // 2 <= kernels.HEAT_REACH
                           else None for which, k in self._kernels1d.items()}
        # K_τ = h² G ∗ h_τ tables (τ = Δt/3, 2Δt/3, 0): the Schur complements and the
        # streamfunction of the surface forcing
        self._schur_kernels = [kernel_table(g.nx, g.ny, g.h, a) for a in (a1, a2, 0.0)]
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
        self._pose_alpha: float | None = None
        self._delta = cfg.body.delta if cfg.body is not None else DeltaKind.SMOOTH3
        self._schur = MovingSchurSolver(g, self._schur_kernels, delta=self._delta)
        self._compact = None
        if self.body is not None:
            # every pose's patch lies in the disc of radius r_body about the pivot
            lo, hi = self.pivot - r_body, self.pivot + r_body
            box = patch_bounds(g, np.array([lo, hi]), margin=6)
            self._compact = CompactPoisson((g.nx, g.ny), box, self._schur_kernels)
            # the same disc's cells carry the surface-pressure probes (≤ 3Δx outside the surface)
            self._pressure_box = (box[0], min(box[1], g.nx - 1), box[2], min(box[3], g.ny - 1))
        self._box_pressure_poisson: BoxPoisson | None = None
        # a pose change below this angle moves no surface point by more than 1e-9 Δx
        self._pose_tol = 1e-9 * g.h / max(r_body, g.h)
        self.omega = np.zeros((g.nx, g.ny)) if initial_vorticity is None else np.array(initial_vorticity, float)
        if self.omega.shape != (g.nx, g.ny):
            raise StateError(f"initial vorticity has shape {self.omega.shape}, expected {(g.nx, g.ny)}")
        self.psi = self.poisson.solve(self.omega)
        self.force_points = np.zeros((0 if self.body is None else self.body.n, 2))  # on the fluid
        self._system = System(self.heat, self.poisson.solve, self.rhs, self.constrain, self.heat_compact,
                              self.streamfunction_compact, self.mask)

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
        return self._schur.builds

    def _schur_at(self, alpha: float, points: np.ndarray) -> MovingSchurSolver:
        if self._pose_alpha is None or abs(alpha - self._pose_alpha) > self._pose_tol:
            self._schur.set_pose(points)
            self._pose_alpha = alpha
        return self._schur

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
        w, psi, F = if_herk_step(self._system, self.omega, self.psi, self.t, self.dt)
        self.step_index += 1
        self.t = self.step_index * self.dt
        self.omega, self.psi, self.force_points = w, psi, F

    def check_health(self) -> None:
        if not np.isfinite(self.omega).all():
            bad = np.argwhere(~np.isfinite(self.omega))[0]
            x, y = self.grid.xn[bad[0]], self.grid.yn[bad[1]]
            raise BlowUpError("non-finite vorticity", self.t, self.step_index, f"first at (x, y) = ({x:.3f}, {y:.3f})")
        u, v = self.velocity(self.psi)
        uc, vc = self.grid.cell_velocity(u, v)
        i, j = np.unravel_index(int(np.argmax(np.abs(uc) + np.abs(vc))), uc.shape)
        scale = self.dt / self.grid.h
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
        n_target = int(math.floor(t_next / self.dt + 1e-9))
        while self.step_index < n_target:
            self.step()
        self.check_health()

    # -- diagnostics ------------------------------------------------------------------------
    def body_force(self) -> np.ndarray:
        if self.body is None:
            return np.zeros(2)
        """Force on the body (inertial axes): −Σ F_k plus the rate of change of the momentum of
        the rigidly moving fluid inside the body, A(Ω̇ ẑ × r_c − Ω² r_c)."""
        alpha, alpha_dot, alpha_ddot = self.motion.kinematics(self.t)
        omega, omega_dot = -alpha_dot, -alpha_ddot
        r_c = rotation(-alpha) @ (self.body.centroid - self.pivot)
        internal = self.body.area * (omega_dot * np.array([-r_c[1], r_c[0]]) - omega**2 * r_c)
        return -self.force_points.sum(axis=0) + internal

    def coefficients(self) -> tuple[float, float]:
        F = self.body_force()
        speed = float(np.hypot(*self.U)) or 1.0  # fluid at rest: unit reference speed along x
        e_d = self.U / speed if self.U.any() else np.array([1.0, 0.0])
        e_l = np.array([-e_d[1], e_d[0]])
        q = 0.5 * speed**2 * self.config.body.size
        return float(F @ e_l / q), float(F @ e_d / q)

    def pressure_field(self, velocity: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """P_B − P_B∞ at cell centres (P_B = p + |u|²/2): ∇²P_B = ∇·(−ω×u + f_IB + F_gust).
        ``velocity``: the current face velocity, if the caller already has it."""
        g = self.grid
        if self._pressure_poisson is None:
            self._pressure_poisson = FreeSpacePoisson(g.nx - 1, g.ny - 1, g.h)
        return self._pressure_poisson.solve(-self._pressure_source(velocity))

    def _pressure_near(self, cells: np.ndarray, velocity: tuple[np.ndarray, np.ndarray]) -> tuple[np.ndarray, int, int]:
        """(P_B − P_B∞ on a block of cells, its first cell's indices) covering the fractional
        cell indices ``cells`` (…, 2) for bilinear probing: the body's box when they fit in it
        (:class:`BoxPoisson`), else the whole field."""
        if self.body is not None:
            i0, i1, j0, j1 = self._pressure_box
            ci, cj = cells[..., 0], cells[..., 1]
            if ci.min() >= i0 and ci.max() <= i1 - 1 and cj.min() >= j0 and cj.max() <= j1 - 1:
                if self._box_pressure_poisson is None:
                    g = self.grid
                    self._box_pressure_poisson = BoxPoisson((g.nx - 1, g.ny - 1), self._pressure_box, g.h)
                return self._box_pressure_poisson.solve(-self._pressure_source(velocity)), i0, j0
        return self.pressure_field(velocity), 0, 0

    def _pressure_source(self, velocity: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """∇·(−ω×u + f_IB + F_gust) at cell centres: the Lamb vector's part in one compiled pass,
        the forcing's on the pose's patch, the gust's from its tabulated divergence."""
        g = self.grid
        u, v = velocity if velocity is not None else self.velocity(self.psi)
        s = kernels.lamb_divergence(self.omega, u, v, g.h, np.empty((g.nx - 1, g.ny - 1)))
        if self.body is not None:
            pts, _, kin = self.body_state(self.t)
            patch = self._schur_at(kin[0], pts).current  # the forcing lives on the pose's patch
            fu, fv = patch.cp.regularize(self.force_points)
            (i0, j0), sub = patch.origin, patch.sub
            # its faces padded by one: the divergence reaches the cells either side of them
            pu, pv = np.zeros((sub.nx + 2, sub.ny + 1)), np.zeros((sub.nx + 1, sub.ny + 2))
            pu[1:-1, 1:-1], pv[1:-1, 1:-1] = fu, fv
            d = g.divergence(pu, pv)  # on the cells (i0 − 1 …, j0 − 1 …)
            a0, b0 = max(i0 - 1, 0), max(j0 - 1, 0)
            a1, b1 = min(i0 - 1 + d.shape[0], g.nx - 1), min(j0 - 1 + d.shape[1], g.ny - 1)
            s[a0:a1, b0:b1] += d[a0 - i0 + 1 : a1 - i0 + 1, b0 - j0 + 1 : b1 - j0 + 1]
        if self.gust is not None:
            self.gust.add_force_divergence(s, self.t)
        return s

    def surface_pressure(self, fractions: np.ndarray | None = None, distance: float | None = None) -> np.ndarray:
        """Cp at arc-length fractions (default: the sensors), Cp = (2(P_B − P_B∞) + |U∞|² − |u|²)/|U∞|².

        Probed along the outward normal: at ``distance`` if given, otherwise extrapolated linearly
        to the wall from probes at 2Δx and 3Δx (outside the delta function's smearing; the linear
        term carries the ∂p/∂n = u_t²/R curvature gradient, large at the leading edge)."""
        if self.body is None:
            return np.zeros(0)
        g = self.grid
        fr = self.sensor_fractions if fractions is None else np.asarray(fractions, float)
        p0, n0 = (self._sensor_pts0, self._sensor_nrm0) if fractions is None else self.body.at_arc(fr)
        R = rotation(-self.motion.kinematics(self.t)[0])
        base, normals = (p0 - self.pivot) @ R.T + self.pivot, n0 @ R.T
        u, v = self.velocity(self.psi)
        depths = (distance,) if distance is not None else (2.0 * g.h, 3.0 * g.h)
        nodes = np.stack([(base + d * normals - (g.x0, g.y0)) / g.h for d in depths])  # fractional node indices
        P, ci0, cj0 = self._pressure_near(nodes - 0.5, (u, v))
        speed2 = float(self.U @ self.U) or 1.0

        def probe(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
            pb = map_coordinates(P, (ix - 0.5 - ci0, iy - 0.5 - cj0), order=1)
            uu = map_coordinates(u, (ix, iy - 0.5), order=1)
            vv = map_coordinates(v, (ix - 0.5, iy), order=1)
            return (2 * pb + speed2 - (uu**2 + vv**2)) / speed2

        cp = [probe(q[:, 0], q[:, 1]) for q in nodes]
        return cp[0] if distance is not None else 3.0 * cp[0] - 2.0 * cp[1]

    def traction_force(self, n_points: int | None = None,
                       distance: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(pressure force, viscous force) on the body, integrated from the surface pressure and
        the wall shear μ(ω_w − 2Ω)(ẑ × n) at ``n_points`` evenly spaced surface points; ω_w is
        extrapolated linearly from probes 2Δx and 3Δx outside the surface. An independent check
        of the forcing-based force :meth:`body_force`."""
        g = self.grid
        n = n_points or 4 * self.body.n
        fr = (np.arange(n) + 0.5) / n
        ds = self.body.perimeter / n
        cp = self.surface_pressure(fr, distance)
        p0, n0 = self.body.at_arc(fr)
        alpha, alpha_dot, _ = self.motion.kinematics(self.t)
        R = rotation(-alpha)
        normals = n0 @ R.T
        base = (p0 - self.pivot) @ R.T + self.pivot
        speed2 = float(self.U @ self.U) or 1.0
        f_pressure = -(0.5 * speed2 * cp[:, None] * normals).sum(axis=0) * ds
        w = []
        for d in (2.0 * g.h, 3.0 * g.h):
            q = base + d * normals
            w.append(map_coordinates(self.omega, ((q[:, 0] - g.x0) / g.h, (q[:, 1] - g.y0) / g.h), order=1))
        omega_wall = 3.0 * w[0] - 2.0 * w[1]
        tangent = np.stack([-normals[:, 1], normals[:, 0]], axis=1)  # ẑ × n
        f_viscous = (self.nu * (omega_wall - 2.0 * (-alpha_dot))[:, None] * tangent).sum(axis=0) * ds
        return f_pressure, f_viscous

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


def simulate(config: SolverConfig, progress: bool = False,
             alpha_fn: Callable[[float], float] | None = None) -> SimulationResult:
    """Run one case (see :func:`solver_fmu.run.simulate`)."""
    from .run import simulate as _simulate

    return _simulate(config, progress=progress, alpha_fn=alpha_fn)
