"""The time-step rule: the stability bound of IF-HERK's explicit stages (von Neumann
amplification), the bound on the gust-induced speed it relies on, and the default Δt."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from .bodies import make_body
from .config import SolverConfig

#: The explicit part of IF-HERK has the stability polynomial R(z) = 1 + z + z²/2 + z³/6 (that of
#: classical RK3: the tableau is third order), stable on the imaginary axis for |z| ≤ √3; the
#: eigenvalues of the discrete advection are bounded by (|u| + |v|)/Δx.
ADVECTIVE_LIMIT = math.sqrt(3.0)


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
    """The constant rule Δt = min(Fo·Re·Δx², cfl·Δx/U_ref) (MISSION §7) with U_ref = |U∞| +
    max|α̇|·r_body + the bound on the gust-induced speed: the paper's gusts drive velocities of up
    to ~15 U∞. With U_ref ≥ |u|, cfl ≤ 1 keeps (|u| + |v|)Δt/Δx ≤ √2 below the limit √3. The
    Fourier number Fo = a = νΔt/Δx² is the accuracy cap (``SolverConfig.fourier``, measured:
    docs/timestep.md)."""
    u_ref = max(math.hypot(*cfg.freestream) + cfg.motion.max_rate() * r_body + gust_speed(cfg), 1e-12)
    return min(accuracy_time_step(cfg), cfg.cfl * cfg.dx / u_ref)


def accuracy_time_step(cfg: SolverConfig) -> float:
    """The accuracy cap Δt ≤ Fo·Δx²/ν (a = νΔt/Δx² ≤ ``cfg.fourier``)."""
    return cfg.fourier * cfg.dx**2 / cfg.nu


def body_radius(cfg: SolverConfig) -> float:
    """Largest distance of a surface point from the pivot (0 without a body)."""
    if cfg.body is None:
        return 0.0
    body = make_body(cfg.body, cfg.dx)
    return float(np.max(np.hypot(*(body.points - np.asarray(cfg.motion.pivot)).T)))


def ladder_interval(cfg: SolverConfig) -> float | None:
    """The storage interval Δt_store of the Δt ladder Δt = Δt_store/k, or None (a constant Δt:
    no ``store_interval``)."""
    return cfg.store_interval


def time_step(cfg: SolverConfig) -> float:
    """The constant step of a case: ``cfg.dt``, or the constant rule (:func:`auto_time_step`),
    rounded down onto the ladder Δt_store/k when the case has a storage interval. An adaptive
    case (``store_interval`` set, ``dt`` None) takes this step wherever the gust forcing is on
    and larger ones elsewhere (:class:`TimeStepLadder`)."""
    if cfg.dt is not None:
        return cfg.dt
    dt = auto_time_step(cfg, body_radius(cfg))
    interval = ladder_interval(cfg)
    return dt if interval is None else interval / math.ceil(interval / dt - 1e-9)


#: Target of the measured advective CFL number (|u| + |v|)Δt/Δx at the start of an interval
#: (× ``cfg.cfl``), away from the gust forcing: the limit √3 leaves 24 % for the flow speed to
#: grow within one interval (after the pulse it decays; docs/timestep.md).
MEASURED_CFL = 1.4

#: Largest distance a surface point may move in one step while the body pitches, in Δx: the
#: moving forcing's error at the trailing edge (Cp of the sensor nearest it) dominates a fast
#: ramp's (docs/timestep.md).
BODY_CFL = 0.1

#: The gust forcing counts as on within this many σ_t of t₀ (its amplitude e^{−9} ≈ 1e-4 there).
GUST_WINDOW_SIGMAS = 3.0


class TimeStepLadder:
    """Δt per storage interval: Δt = Δt_store/k with the smallest integer k for which
    - Δt ≤ the accuracy cap (a ≤ Fo),
    - Δt ≤ MEASURED_CFL·cfl·Δx / (max(|u| + |v|) measured at the interval's start + max|α̇|·r_body
      over the interval),
    - Δt ≤ BODY_CFL·Δx / (max|α̇|·r_body) over the interval while the body pitches,
    - Δt ≤ the constant gust rule cfl·Δx/(|U∞| + max|α̇|·r_body + the gust-speed bound) wherever
      the gust forcing is on within the interval or the next one (look-ahead: the forcing is
      known, so Δt is already small when the pulse starts)."""

    adaptive = True

    def __init__(self, cfg: SolverConfig, r_body: float, rate: Callable[[float], float]) -> None:
        self.cfg, self.r_body, self.rate = cfg, r_body, rate
        self.interval = cfg.store_interval
        self.k0 = max(1, round(self.interval / time_step(cfg)))  # the constant rule's k: the first tables
        self.accuracy = accuracy_time_step(cfg)
        g = cfg.gust
        w = 0.0 if g is None else GUST_WINDOW_SIGMAS * g.sigma_t
        self.gust_on = None if g is None else (g.t0 - w, g.t0 + w)
        u_ref = math.hypot(*cfg.freestream) + cfg.motion.max_rate() * r_body + gust_speed(cfg)
        self.gust_dt = cfg.cfl * cfg.dx / max(u_ref, 1e-12)

    def max_rate(self, t0: float, t1: float, n: int = 9) -> float:
        return max(abs(self.rate(t0 + (t1 - t0) * i / (n - 1))) for i in range(n))

    def k(self, t: float, speed: float) -> int:
        """k for the interval that starts at ``t``, the flow's max(|u| + |v|) there being ``speed``."""
        T = self.interval
        dt = min(self.accuracy, MEASURED_CFL * self.cfg.cfl * self.cfg.dx
                 / max(speed + self.max_rate(t, t + T) * self.r_body, 1e-12))
        body = self.max_rate(t, t + T) * self.r_body
        if body > 0:
            dt = min(dt, BODY_CFL * self.cfg.dx / body)
        if self.gust_on is not None and t < self.gust_on[1] and t + 2 * T > self.gust_on[0]:
            dt = min(dt, self.gust_dt)
        return max(1, math.ceil(T / dt - 1e-9))

    def choose(self, t: float, speed: Callable[[], float]) -> int:
        """k of the interval that starts at ``t`` (``speed()``: the flow's max(|u| + |v|) now)."""
        return self.k(t, speed())


class FixedSteps:
    """A constant Δt: every interval of the storage grid (T = ``interval``) in ``k0`` steps of
    T/k0; without a storage grid T = Δt and k0 = 1."""

    adaptive = False

    def __init__(self, interval: float, k0: int) -> None:
        self.interval, self.k0 = interval, k0

    def choose(self, t: float, speed: Callable[[], float]) -> int:
        return self.k0


def step_policy(cfg: SolverConfig, r_body: float, rate: Callable[[float], float]) -> TimeStepLadder | FixedSteps:
    """The Δt policy of a case: the ladder (a storage grid, no ``dt``) or fixed steps (``dt``
    given, or no storage grid: the constant rule). ``rate(t)``: α̇ of the body's motion."""
    if cfg.dt is None and cfg.store_interval is not None:
        return TimeStepLadder(cfg, r_body, rate)
    dt0 = time_step(cfg) if cfg.dt is None else cfg.dt
    interval = cfg.store_interval if cfg.store_interval is not None else dt0
    return FixedSteps(interval, max(1, round(interval / dt0)))
