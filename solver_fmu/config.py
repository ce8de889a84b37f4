"""Frozen, self-validating configuration of one flow case (MISSION §1 defaults).

Units: lengths in chords c, times in c/U∞, velocities in U∞, angles in radians. The setup reads
like the physics: grid → body → motion → gust → run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum, StrEnum

from .errors import ConfigError

#: Paper's recorded window, fixed in the inertial frame: (x_min, x_max, y_min, y_max).
PAPER_CROP = (-1.5, 3.3, -1.2, 1.2)
#: Paper's computational domain.
PAPER_DOMAIN = (-2.0, 4.0, -2.0, 2.0)
#: The paper's snapshot cadence (3 steps of its Δt_s ≈ 0.008): SolverConfig's storage grid.
PAPER_STORE_INTERVAL = 0.024
#: Version of the dict :meth:`SolverConfig.to_dict` writes. A dict without ``config_version`` was
#: written before it existed and reads with :data:`UNVERSIONED_DEFAULTS` for the fields it lacks.
CONFIG_VERSION = 1
#: What a field missing from a dict without ``config_version`` meant when it was written: no
#: far-wake buffer (vorticity dropped at the edge) and no storage grid (a constant Δt, snapshots
#: every ``store_every`` steps).
UNVERSIONED_DEFAULTS = {"wake": None, "store_interval": None}


class _DefaultGrid:
    """The default of ``SolverConfig.store_interval``: the paper's storage grid
    (:data:`PAPER_STORE_INTERVAL`) on the adaptive Δt ladder, or, with a given ``dt``, none."""

    def __repr__(self) -> str:
        return "DEFAULT_GRID"


DEFAULT_GRID = _DefaultGrid()


def _require(cond: bool, parameter: str, value: object, expected: str) -> None:
    if not cond:
        raise ConfigError(parameter, value, expected)


def _finite(x: float) -> bool:
    return isinstance(x, int | float) and math.isfinite(x)


class BodyKind(StrEnum):
    NACA0012 = "naca0012"
    CIRCLE = "circle"
    ELLIPSE = "ellipse"
    FLAT_PLATE = "flat_plate"


class DeltaKind(StrEnum):
    """Regularized delta function of the immersed-boundary coupling (``solver_fmu.ib``)."""

    ROMA3 = "roma3"  # Roma, Peskin & Berger (1999) 3-point
    PESKIN4 = "peskin4"  # Peskin (2002) 4-point
    SMOOTH3 = "smooth3"  # Yang et al. (2009) smoothed 3-point (Roma's convolved with a one-cell box): the default


@dataclass(frozen=True)
class BodyConfig:
    """Rigid body geometry. ``size`` is the chord (NACA, ellipse, plate) or the diameter
    (circle). For the NACA 0012 the leading edge sits at ``center`` (the origin by default);
    circle and ellipse are centred on ``center``; ``thickness`` is the minor/major axis ratio of
    an ellipse (a flat plate is an ellipse of small thickness)."""

    kind: BodyKind = BodyKind.NACA0012
    size: float = 1.0
    center: tuple[float, float] = (0.0, 0.0)
    thickness: float = 0.12
    spacing_factor: float = 1.4  # surface-point spacing in units of Δx
    delta: DeltaKind = DeltaKind.SMOOTH3

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", BodyKind(self.kind))
        try:
            object.__setattr__(self, "delta", DeltaKind(self.delta))
        except ValueError:
            raise ConfigError("body.delta", self.delta, f"one of {[d.value for d in DeltaKind]}") from None
        object.__setattr__(self, "center", tuple(float(c) for c in self.center))
        _require(_finite(self.size) and self.size > 0, "body.size", self.size, "a positive length")
        _require(
            _finite(self.thickness) and 0 < self.thickness <= 1,
            "body.thickness",
            self.thickness,
            "a ratio in (0, 1]",
        )
        _require(
            _finite(self.spacing_factor) and 0.8 <= self.spacing_factor <= 2.0,
            "body.spacing_factor",
            self.spacing_factor,
            "a surface spacing between 0.8 and 2.0 grid cells",
        )


class MotionKind(StrEnum):
    FIXED = "fixed"  # α(t) = alpha0
    RAMP = "ramp"  # Eldredge smooth ramp (MISSION §1)
    TABLE = "table"  # α from a monotone-in-time table, cubic-spline interpolated
    EXTERNAL = "external"  # α set from outside at each communication step (FMU input)


@dataclass(frozen=True)
class MotionConfig:
    """Rigid pitch about ``pivot`` (nose-up positive, radians).

    Ramp (Eldredge et al. 2009): α(t) = α₀ + (α̇₀/2a_s) ln[cosh(a_s(t−t_r))/cosh(a_s(t−t_r−Δt_r))]
    + Δα/2 with Δt_r = Δα/α̇₀ and α̇₀ = 2K U∞/c. For ``TABLE`` give ``table_t`` (strictly
    increasing) and ``table_alpha``. ``alpha_rate_bound`` bounds |α̇| for the time-step choice of
    ``EXTERNAL`` motion (whose future is unknown)."""

    kind: MotionKind = MotionKind.RAMP
    alpha0: float = 0.0
    delta_alpha: float = math.pi / 6
    t_ramp: float = 1.0
    K: float = 0.125
    a_s: float = 11.0
    pivot: tuple[float, float] = (0.25, 0.0)
    table_t: tuple[float, ...] = ()
    table_alpha: tuple[float, ...] = ()
    alpha_rate_bound: float = 2.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "kind", MotionKind(self.kind))
        object.__setattr__(self, "pivot", tuple(float(c) for c in self.pivot))
        object.__setattr__(self, "table_t", tuple(float(v) for v in self.table_t))
        object.__setattr__(self, "table_alpha", tuple(float(v) for v in self.table_alpha))
        for name in ("alpha0", "delta_alpha", "t_ramp", "K", "a_s", "alpha_rate_bound"):
            value = getattr(self, name)
            _require(_finite(value), f"motion.{name}", value, "a finite number")
        _require(
            abs(self.alpha0) <= math.pi / 2, "motion.alpha0", self.alpha0, "|α₀| ≤ π/2 rad"
        )
        if self.kind is MotionKind.RAMP:
            _require(0 < self.K <= 5.0, "motion.K", self.K, "a pitch rate K in (0, 5]")
            _require(self.a_s > 0, "motion.a_s", self.a_s, "a positive smoothing parameter")
            _require(self.t_ramp >= 0, "motion.t_ramp", self.t_ramp,
                     "a ramp start ≥ 0 (the run starts from the steady state at α₀ at t = 0)")
            _require(
                abs(self.alpha0 + self.delta_alpha) <= math.pi / 2,
                "motion.delta_alpha",
                self.delta_alpha,
                "α₀ + Δα within ±π/2 rad",
            )
        if self.kind is MotionKind.TABLE:
            t, a = self.table_t, self.table_alpha
            _require(len(t) >= 2, "motion.table_t", t, "at least two times")
            _require(len(a) == len(t), "motion.table_alpha", len(a), f"{len(t)} values (as table_t)")
            _require(
                all(t1 > t0 for t0, t1 in zip(t, t[1:], strict=False)),
                "motion.table_t",
                t,
                "strictly increasing times",
            )
            _require(all(map(_finite, a)), "motion.table_alpha", a, "finite angles")
        _require(self.alpha_rate_bound >= 0, "motion.alpha_rate_bound", self.alpha_rate_bound, "≥ 0")

    @property
    def alpha_rate_nominal(self) -> float:
        return 2.0 * self.K

    def max_rate(self) -> float:
        """Upper bound of |α̇| over the run (for the CFL-based time step)."""
        if self.kind is MotionKind.FIXED:
            return 0.0
        if self.kind is MotionKind.RAMP:
            return abs(self.alpha_rate_nominal) if self.delta_alpha != 0 else 0.0
        if self.kind is MotionKind.TABLE:
            t, a = self.table_t, self.table_alpha
            return max(abs((a1 - a0) / (t1 - t0)) for t0, t1, a0, a1 in zip(t, t[1:], a, a[1:], strict=False)) * 1.5
        return self.alpha_rate_bound


@dataclass(frozen=True)
class GustConfig:
    """Gaussian body-force gust (MISSION §1):
    F = ρU∞c² (D_x, D_y)/(π^{3/2} σ_x σ_y σ_t) exp[−(x−x₀)²/σ_x² − (y−y₀)²/σ_y² − (t−t₀)²/σ_t²]."""

    Dx: float = 2.0
    Dy: float = 0.0
    sigma_x: float = 0.1
    sigma_y: float = 0.1
    sigma_t: float = 0.1
    x0: float = -0.8
    y0: float = 0.0
    t0: float = 1.0

    def __post_init__(self) -> None:
        for name in ("Dx", "Dy", "sigma_x", "sigma_y", "sigma_t", "x0", "y0", "t0"):
            value = getattr(self, name)
            _require(_finite(value), f"gust.{name}", value, "a finite number")
        for name in ("sigma_x", "sigma_y", "sigma_t"):
            value = getattr(self, name)
            _require(value > 0, f"gust.{name}", value, "a positive width")
        _require(abs(self.Dx) <= 20 and abs(self.Dy) <= 20, "gust.Dy", self.Dy, "|D| ≤ 20")


def _body_reach(body: BodyConfig, pivot: tuple[float, float]) -> float:
    """Radius about ``pivot`` of a disc that holds the body at every angle."""
    cx, cy = body.center[0] - pivot[0], body.center[1] - pivot[1]
    if body.kind is BodyKind.NACA0012:  # leading edge at the centre, chord along x
        return max(math.hypot(cx, cy), math.hypot(cx + body.size, cy)) + 0.1 * body.size
    return math.hypot(cx, cy) + 0.5 * body.size


@dataclass(frozen=True)
class WakeConfig:
    """The far-wake buffer (:mod:`solver_fmu.wake`, docs/wake.md): every ``every`` steps the
    vorticity within ``buffer`` of the domain's outflow edge x_max (and within ``lateral`` of its
    lateral edges; 0: none) becomes coarse vortex blobs on a lattice of spacing ``spacing`` (a
    multiple ≥ 2 of Δx: :meth:`ratio`), which
    move with the flow and keep acting on it (their Biot–Savart streamfunction is added to the
    grid's) until they pass x_max + ``length`` or leave ``margin`` beyond the lateral edges (fading
    out over the last ``fade_length``). What a transfer changes in ψ near the grid (the coarse
    lattice's quadrupole error) relaxes over ``fade_time`` instead of acting at once."""

    buffer: float = 0.5
    lateral: float = 0.5  # the Fig. 4 gust's vortex leaves through y = −2 (docs/wake.md)
    length: float = 12.0
    margin: float = 2.0
    spacing: float = 0.16
    every: int = 3
    fade_time: float = 0.1
    fade_length: float = 2.0

    def __post_init__(self) -> None:
        _require(_finite(self.fade_time) and self.fade_time > 0, "wake.fade_time", self.fade_time, "a time > 0")
        for name in ("buffer", "lateral", "length", "margin", "fade_length"):
            value = getattr(self, name)
            _require(_finite(value) and value >= 0, f"wake.{name}", value, "a finite length ≥ 0")
        _require(_finite(self.spacing) and 0 < self.spacing <= 1.0, "wake.spacing", self.spacing,
                 "a coarse-lattice spacing in (0, 1] chords")
        _require(isinstance(self.every, int) and 1 <= self.every <= 50, "wake.every", self.every,
                 "an integer number of steps in [1, 50]")

    def ratio(self, dx: float) -> int:
        """Coarse lattice spacing in fine cells: ``spacing``/Δx rounded, at least 2."""
        return max(2, round(self.spacing / dx))

    def band(self, dx: float) -> float:
        """Width of the outflow band at grid spacing ``dx``: ``buffer``, widened to
        :meth:`min_buffer` on coarse grids."""
        return max(self.buffer, self.min_buffer(dx))

    def side_band(self, dx: float) -> float:
        """Width of the lateral bands (0: none)."""
        return max(self.lateral, self.min_buffer(dx)) if self.lateral > 0 else 0.0

    def min_buffer(self, dx: float) -> float:
        """The narrowest band that vorticity cannot cross between two transfers: a step's three
        explicit stages widen a field's support by up to 3 cells (the cut the transfer leaves is
        sharp), for ``every`` steps, plus 2 cells."""
        return (3 * self.every + 2) * dx


#: The far-wake buffer's settings (issue 17, docs/wake.md): SolverConfig's default since the
#: dataset was regenerated and the shipped model retrained on it (models/latentgust-cpu-v2; v3 on the
#: same plan).
DEFAULT_WAKE = WakeConfig()


def parse_wake(value: str) -> WakeConfig | None:
    """The wake rule a text names (the solver FMU's ``wake`` parameter): 'buffer' (DEFAULT_WAKE),
    'drop' (None: vorticity dropped at the edge) or a JSON object of WakeConfig fields."""
    want = "'buffer', 'drop' or a JSON object of WakeConfig fields"
    if value == "buffer":
        return DEFAULT_WAKE
    if value == "drop":
        return None
    try:
        fields = json.loads(value)
        if not isinstance(fields, dict):
            raise TypeError("not a JSON object")
        return WakeConfig(**fields)
    except (TypeError, ValueError) as err:
        raise ConfigError("wake", value, f"{want} ({err})") from None


def wake_fields(value: str) -> dict | None:
    """The WakeConfig fields (None: dropped) a ``wake`` text names (:func:`parse_wake`): the form
    a model card's ``grid.wake`` carries."""
    w = parse_wake(value)
    return None if w is None else dataclasses.asdict(w)


def wake_parameter(fields: dict | None) -> str:
    """The ``wake`` text (the solver FMU's parameter) for a card's ``grid.wake`` entry."""
    return "drop" if fields is None else json.dumps(fields, sort_keys=True)


@dataclass(frozen=True)
class DomainPreset:
    """A named vorticity domain and what happens at its edge (``wake`` None: vorticity dropped)."""

    name: str
    description: str
    domain: tuple[float, float, float, float]
    wake: WakeConfig | None

    def fields(self) -> dict:
        """The SolverConfig fields of the preset."""
        return {"domain": self.domain, "wake": self.wake}


#: name → preset. ``paper``: the paper's (−2, 4) × (−2, 2), vorticity dropped at the edge (kept
#: for reproduction); ``buffer``: the same grid with the far-wake buffer (issue 17, docs/wake.md),
#: SolverConfig's default.
DOMAIN_PRESETS: dict[str, DomainPreset] = {p.name: p for p in (
    DomainPreset("paper", "the paper's domain; vorticity leaving it is dropped", PAPER_DOMAIN, None),
    DomainPreset("buffer", "the paper's grid; vorticity leaving it kept as coarse vortex blobs (far-wake buffer)",
                 PAPER_DOMAIN, DEFAULT_WAKE),
)}


@dataclass(frozen=True)
class SolverConfig:
    """One flow case. Defaults: the paper's NACA 0012 at Re = 100, Δx = 0.02, a K = 0.125 ramp,
    no gust, 6 convective times, stored exactly every 0.024 (:data:`PAPER_STORE_INTERVAL`) with the
    adaptive Δt = 0.024/k: the grid of the CLI, the named cases and the datasets.

    ``domain`` is the vorticity-carrying region (x_min, x_max, y_min, y_max) of the inertial
    grid; the velocity is that of an unbounded fluid (lattice Green's function), so nothing
    confines the flow at its edge. ``wake``: vorticity that reaches the edge is kept as coarse
    vortex blobs that go on acting on the flow (:class:`WakeConfig`); None drops it (the paper).
    Named pairs of the two: :data:`DOMAIN_PRESETS`.
    ``dt`` None picks the step: with ``store_interval``, per storage interval Δt = interval/k from
    the measured flow speed, the known gust forcing and the accuracy cap a = νΔt/Δx² ≤ ``fourier``
    (:class:`solver_fmu.timestep.TimeStepLadder`); without, the constant rule Δt = min(fourier·Δx²/ν,
    cfl·Δx/U_ref) with U_ref = U∞ + max|α̇|·r_body + the peak gust-induced speed
    (:func:`solver_fmu.timestep.auto_time_step`). A given ``dt`` must divide ``store_interval``.
    ``store_interval`` left at its default is the 0.024 grid without ``dt`` and none with one
    (snapshots every ``store_every`` steps of the constant Δt); give ``store_interval=None`` for the
    constant rule without ``dt``.
    """

    reynolds: float = 100.0
    dx: float = 0.02
    domain: tuple[float, float, float, float] = PAPER_DOMAIN
    wake: WakeConfig | None = DEFAULT_WAKE  # the far-wake buffer; None: vorticity past the edge dropped (the paper)
    crop: tuple[float, float, float, float] = PAPER_CROP
    body: BodyConfig | None = field(default_factory=BodyConfig)  # None: free flow (verification)
    motion: MotionConfig = field(default_factory=MotionConfig)
    gust: GustConfig | None = None
    t_final: float = 6.0
    dt: float | None = None
    cfl: float = 1.0
    fourier: float = 0.3  # accuracy cap a = νΔt/Δx² ≤ fourier (docs/timestep.md)
    store_every: int = 3
    # snapshots exactly at its multiples, Δt = interval/k (adaptive); None: every store_every steps
    store_interval: float | None = DEFAULT_GRID  # type: ignore[assignment]
    max_snapshots: int | None = None
    sensors: tuple[float, ...] | None = None  # arc-length fractions; None = the 11 paper sensors
    start: str = "steady"  # "steady" (precursor state at α₀) or "rest"
    precursor_time: float = 20.0
    freestream: tuple[float, float] = (1.0, 0.0)

    def __post_init__(self) -> None:
        if self.store_interval is DEFAULT_GRID:
            object.__setattr__(self, "store_interval", PAPER_STORE_INTERVAL if self.dt is None else None)
        object.__setattr__(self, "domain", tuple(float(v) for v in self.domain))
        object.__setattr__(self, "crop", tuple(float(v) for v in self.crop))
        object.__setattr__(self, "freestream", tuple(float(v) for v in self.freestream))
        if self.sensors is not None:
            object.__setattr__(self, "sensors", tuple(float(s) for s in self.sensors))
        _require(_finite(self.reynolds) and self.reynolds > 0, "reynolds", self.reynolds, "Re > 0")
        _require(self.reynolds <= 1e4, "reynolds", self.reynolds, "Re ≤ 10⁴ (2D laminar solver)")
        _require(_finite(self.dx) and 0 < self.dx <= 0.2, "dx", self.dx, "0 < Δx ≤ 0.2 chords")
        x0, x1, y0, y1 = self.domain
        _require(len(self.domain) == 4 and x1 > x0 and y1 > y0, "domain", self.domain,
                 "(x_min, x_max, y_min, y_max) with x_max > x_min and y_max > y_min")
        n_cells = (x1 - x0) * (y1 - y0) / self.dx**2
        _require(n_cells <= 4e6, "dx", self.dx, f"a grid of at most 4·10⁶ cells (got {n_cells:.3g})")
        c0, c1, d0, d1 = self.crop
        _require(c1 > c0 and d1 > d0 and c0 >= x0 and c1 <= x1 and d0 >= y0 and d1 <= y1,
                 "crop", self.crop, f"a window inside the domain {self.domain}")
        if self.wake is not None:
            w = self.wake
            _require(isinstance(w, WakeConfig), "wake", w, "a WakeConfig or None")
            _require(self.freestream[0] > 0, "wake", w, f"None with the freestream {self.freestream}: the far-wake "
                     "buffer carries a wake out through x_max, so it needs U∞ along +x")
            band, side = self.wake_bands
            _require(band < x1 - x0, "wake", w, f"an outflow band inside the domain {self.domain}")
            if self.body is not None:  # the disc the body sweeps about the pivot stays clear of the band
                r = _body_reach(self.body, self.motion.pivot) + 2 * self.dx
                _require(self.motion.pivot[0] + r <= x1 - band, "wake", (band, side),
                         f"an outflow band (x ≥ {x1 - band:.4g}) clear of the body's disc (radius {r:.3g} about "
                         f"the pivot {self.motion.pivot}); or wake None")
            if self.gust is not None:  # the gust's forcing acts on grid vorticity, not on blobs
                g = self.gust
                _require(g.x0 + 3 * g.sigma_x <= x1 - band and (side == 0 or (
                    g.y0 - 3 * g.sigma_y >= y0 + side and g.y0 + 3 * g.sigma_y <= y1 - side)),
                    "gust.y0" if side else "gust.x0", (g.x0, g.y0),
                    f"a gust (centre ± 3σ) clear of the wake buffer's transfer bands (x ≥ {x1 - band:.4g}"
                    + (f", y within {y0 + side:.4g} … {y1 - side:.4g})" if side else ")"))
        _require(_finite(self.t_final) and self.t_final > 0, "t_final", self.t_final, "> 0")
        if self.dt is not None:
            _require(_finite(self.dt) and 0 < self.dt <= 0.1, "dt", self.dt, "0 < Δt ≤ 0.1")
        _require(0 < self.cfl <= 1.2, "cfl", self.cfl, "a CFL number in (0, 1.2] (√3/√2 ≈ 1.22: stability)")
        _require(0 < self.fourier <= 2.0, "fourier", self.fourier, "a Fourier number in (0, 2]")
        _require(isinstance(self.store_every, int) and self.store_every >= 1,
                 "store_every", self.store_every, "an integer ≥ 1")
        if self.store_interval is not None:
            _require(_finite(self.store_interval) and 0 < self.store_interval <= self.t_final,
                     "store_interval", self.store_interval, f"0 < interval ≤ t_final = {self.t_final}")
            if self.dt is not None:
                k = self.store_interval / self.dt
                _require(abs(k - round(k)) <= 1e-9 * k, "dt", self.dt,
                         f"a step that divides store_interval = {self.store_interval} (Δt = store_interval/k "
                         f"with integer k, e.g. {self.store_interval / max(1, math.ceil(k - 1e-9)):.6g})")
        if self.max_snapshots is not None:
            _require(self.max_snapshots >= 1, "max_snapshots", self.max_snapshots, "≥ 1")
        _require(self.start in ("steady", "rest"), "start", self.start, "'steady' or 'rest'")
        _require(self.precursor_time > 0, "precursor_time", self.precursor_time, "> 0")
        if self.sensors is not None:
            _require(all(0 <= s < 1 for s in self.sensors), "sensors", self.sensors,
                     "arc-length fractions in [0, 1) measured from the trailing edge over the upper side")
        # The body must be resolved: at least 3 cells across the airfoil's thickness and 8 across
        # a circle.
        body = self.body
        thickness = 0.0 if body is None else body.size * (1.0 if body.kind is BodyKind.CIRCLE else body.thickness)
        min_cells = 8 if body is not None and body.kind is BodyKind.CIRCLE else 3
        if body is not None and body.kind is not BodyKind.FLAT_PLATE:
            _require(thickness / self.dx >= min_cells, "dx", self.dx,
                     f"Δx ≤ {thickness / min_cells:.4g} to resolve the {self.body.kind.value} "
                     f"({min_cells} cells across its thickness {thickness:.4g})")
        if self.gust is not None:
            g = self.gust
            _require(x0 + 3 * g.sigma_x <= g.x0 <= x1 - 3 * g.sigma_x, "gust.x0", g.x0,
                     f"a gust centre at least 3σ_x inside the domain x ∈ ({x0}, {x1})")
            _require(y0 + 3 * g.sigma_y <= g.y0 <= y1 - 3 * g.sigma_y, "gust.y0", g.y0,
                     f"a gust centre at least 3σ_y inside the domain y ∈ ({y0}, {y1})")
            _require(g.sigma_x >= self.dx and g.sigma_y >= self.dx, "gust.sigma_x",
                     (g.sigma_x, g.sigma_y), f"gust widths resolved by the grid (≥ Δx = {self.dx})")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def wake_bands(self) -> tuple[float, float]:
        """(outflow band, lateral band) widths of the wake buffer on this grid ((0, 0) without one).
        The lateral bands are left out where they would reach the disc the body sweeps (small
        test domains): there only the outflow band transfers."""
        if self.wake is None:
            return 0.0, 0.0
        band, side = self.wake.band(self.dx), self.wake.side_band(self.dx)
        x0, x1, y0, y1 = self.domain
        if side > 0:
            if self.body is not None:
                r = _body_reach(self.body, self.motion.pivot) + 2 * self.dx
                py = self.motion.pivot[1]
                lo, hi = py - r, py + r
            else:
                lo = hi = 0.5 * (y0 + y1)
            if lo < y0 + side or hi > y1 - side:
                side = 0.0
        return band, side

    @property
    def nu(self) -> float:
        """ν = U c/Re with U = |U∞| (or 1 for fluid at rest) and c the body size."""
        size = 1.0 if self.body is None else self.body.size
        return (math.hypot(*self.freestream) or 1.0) * size / self.reynolds

    def replace(self, **changes: object) -> SolverConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Every field, and ``config_version`` (:data:`CONFIG_VERSION`): :meth:`from_dict` reads it
        back equal."""
        return {"config_version": CONFIG_VERSION, **self._fields_dict(keep_none_wake=True)}

    def _fields_dict(self, keep_none_wake: bool = False) -> dict:
        def conv(obj: object) -> object:
            if dataclasses.is_dataclass(obj):
                return {f.name: conv(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
            if isinstance(obj, Enum):
                return obj.value
            if isinstance(obj, tuple | list):
                return [conv(v) for v in obj]
            return obj

        out = conv(self)
        if out["wake"] is None and not keep_none_wake:
            del out["wake"]
        return out  # type: ignore[return-value]

    @classmethod
    def from_dict(cls, data: dict) -> SolverConfig:
        """The config a dict describes. With ``config_version`` missing fields take today's
        defaults (``from_dict({"config_version": CONFIG_VERSION}) == SolverConfig()``); without it
        (written before versions) they take :data:`UNVERSIONED_DEFAULTS`: no wake key means the
        edge dropped the vorticity, no storage interval a constant Δt."""
        data = dict(data)
        version = data.pop("config_version", None)
        if version is None:
            data = {**UNVERSIONED_DEFAULTS, **data}
        elif version != CONFIG_VERSION:
            raise ConfigError("config_version", version,
                              f"{CONFIG_VERSION} (or none: a config written before versions)")
        if isinstance(data.get("body"), dict):
            data["body"] = BodyConfig(**data["body"])
        if "motion" in data and isinstance(data["motion"], dict):
            data["motion"] = MotionConfig(**data["motion"])
        if data.get("gust") is not None and isinstance(data["gust"], dict):
            data["gust"] = GustConfig(**data["gust"])
        if isinstance(data.get("wake"), dict):
            data["wake"] = WakeConfig(**data["wake"])
        return cls(**data)

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON (what result files and datasets store)."""
        return json.dumps(self.to_dict(), sort_keys=True)

    def identity_json(self) -> str:
        """The JSON the digest and the cache keys hash: every field, sorted, without
        ``config_version`` and without ``wake`` when it is None, i.e. the form configs had before
        either existed, so that a config's digest (dataset provenance, precursor cache keys) does
        not change with the dict's format."""
        return json.dumps(self._fields_dict(), sort_keys=True)

    def digest(self) -> str:
        """Stable hash of every parameter (provenance, cache keys)."""
        return hashlib.sha256(self.identity_json().encode()).hexdigest()[:16]


AlphaFunction = Callable[[float], float]
Floats = Sequence[float]
