"""Dataset presets and the Latin-hypercube sampling of the gust/ramp family (MISSION §1).

A :class:`Preset` says which flow family is sampled (pitch-up ramp, or a fixed airfoil), over
which parameter ranges, with which grid, duration and snapshot count, and with which seed. It
turns into a :class:`~training.dataset.plan.Plan` (the list of solver runs) deterministically: the
same preset and seed give the same configurations bit for bit.

Sampled parameters (names used everywhere in the dataset):

======  ==========================================  =====  ====================
name    meaning                                     unit   paper range
======  ==========================================  =====  ====================
Dy      transverse gust amplitude D_y               1      [−2, 2]
sigma   gust width σ = σ_x = σ_y                    c      [0.05, 0.2]
y0      gust centre height y₀                       c      [−0.25, 0.25]
t0      gust centre time t₀                         c/U∞   [0.3, 2.0]
K       ramp pitch rate K = α̇₀ c / (2 U∞)           1      [0.125, 1.25]
======  ==========================================  =====  ====================

Fixed: D_x = 2.0, x₀ = −0.8 c, σ_t = 0.1 c/U∞, α₀ = 0, Δα = π/6, t_ramp = 1, a_s = 11.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from scipy.stats import qmc

from solver_fmu.cases import GUST_DX, GUST_SIGMA_T, GUST_X0, PAPER_STORE_INTERVAL, paper_gust, paper_ramp
from solver_fmu.cases import fixed as fixed_motion
from solver_fmu.config import GustConfig, MotionConfig, SolverConfig

from .errors import PresetError

__all__ = ["GUST_DX", "GUST_SIGMA_T", "GUST_X0", "Family", "ParameterRange", "Preset", "PRESETS", "get_preset"]


class Family(StrEnum):
    """Which flow family a preset samples."""

    PITCH_RAMP = "pitch-ramp"  # Eldredge ramp 0 → 30°, gust; the paper's main data set
    FIXED_ALPHA = "fixed-alpha"  # airfoil held at α (paper §3.2 shadow-region study), gust


@dataclass(frozen=True)
class ParameterRange:
    """One sampled parameter: uniform (Latin hypercube) over [low, high]."""

    name: str
    low: float
    high: float
    unit: str
    description: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.high >= self.low):
            raise PresetError(f"ranges.{self.name}", (self.low, self.high),
                              "finite bounds with low ≤ high")


PAPER_RANGES: tuple[ParameterRange, ...] = (
    ParameterRange("Dy", -2.0, 2.0, "1", "transverse gust amplitude D_y"),
    ParameterRange("sigma", 0.05, 0.2, "c", "gust width sigma_x = sigma_y"),
    ParameterRange("y0", -0.25, 0.25, "c", "gust centre height y0"),
    ParameterRange("t0", 0.3, 2.0, "c/U", "gust centre time t0"),
    ParameterRange("K", 0.125, 1.25, "1", "ramp pitch rate K = alpha_dot0 c / (2 U)"),
)
GUST_PARAMETERS = ("Dy", "sigma", "y0", "t0")


@dataclass(frozen=True)
class Preset:
    """A reproducible recipe for one dataset.

    ``n_snapshots`` is the number of stored snapshots every case keeps (the first ones; the
    paper keeps 250); the reader enforces it. ``dt`` None lets the solver pick its CFL step per
    case (so each case has its own Δt, as in the paper). ``ramp_references`` (opt-in, False by
    default: it doubles the run time) adds, for every case, the undisturbed ramp-only run with
    the same K on the case's time grid; ``steady_reference`` (True by default) adds the fixed
    airfoil at α = 0 without a gust (the equilibrium of the forecast's equilibrium loss).
    """

    name: str
    family: Family
    n_cases: int
    seed: int
    dx: float
    t_final: float
    n_snapshots: int | None
    ranges: tuple[ParameterRange, ...] = PAPER_RANGES
    store_every: int = 3
    store_interval: float | None = None  # fixed snapshot cadence (overrides store_every)
    dt: float | None = None
    alpha_deg: float = 20.0  # fixed-alpha family only
    t_ramp: float = 1.0
    precursor_time: float = 20.0
    train_fraction: float = 0.7
    ramp_references: bool = False
    steady_reference: bool = True
    description: str = ""
    solver_options: dict = field(default_factory=dict)  # extra SolverConfig fields

    def __post_init__(self) -> None:
        object.__setattr__(self, "family", Family(self.family))
        object.__setattr__(self, "ranges", tuple(self.ranges))
        if not (isinstance(self.n_cases, int) and self.n_cases >= 1):
            raise PresetError("n_cases", self.n_cases, "an integer ≥ 1")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise PresetError("seed", self.seed, "an integer ≥ 0")
        if self.n_snapshots is not None and self.n_snapshots < 1:
            raise PresetError("n_snapshots", self.n_snapshots, "≥ 1 or None")
        if not 0.0 < self.train_fraction < 1.0:
            raise PresetError("train_fraction", self.train_fraction, "a fraction in (0, 1)")
        names = [r.name for r in self.ranges]
        needed = set(self.parameter_names)
        if set(names) != needed:
            raise PresetError("ranges", names, f"exactly the parameters {sorted(needed)}")

    # -- what is sampled ----------------------------------------------------------------------
    @property
    def parameter_names(self) -> tuple[str, ...]:
        if self.family is Family.PITCH_RAMP:
            return GUST_PARAMETERS + ("K",)
        return GUST_PARAMETERS

    def range_of(self, name: str) -> ParameterRange:
        for r in self.ranges:
            if r.name == name:
                return r
        raise PresetError("parameter", name, f"one of {self.parameter_names}")

    def sample(self) -> list[dict[str, float]]:
        """Latin-hypercube sample of the case parameters (seeded; same seed → same bits)."""
        ranges = [self.range_of(n) for n in self.parameter_names]
        unit = qmc.LatinHypercube(d=len(ranges), rng=np.random.default_rng(self.seed)).random(
            self.n_cases
        )
        low = np.array([r.low for r in ranges])
        high = np.array([r.high for r in ranges])
        values = low + unit * (high - low)  # qmc.scale refuses low == high; this does not
        return [
            {r.name: float(v) for r, v in zip(ranges, row, strict=True)} for row in values
        ]

    def split(self, case_ids: list[str]) -> dict[str, list[str]]:
        """Case-wise train/test split (seeded from ``seed``, independent of the sample)."""
        rng = np.random.default_rng([self.seed, 7001])
        order = rng.permutation(len(case_ids))
        n_train = int(round(self.train_fraction * len(case_ids)))
        n_train = min(max(n_train, 1), len(case_ids) - 1) if len(case_ids) > 1 else len(case_ids)
        train = sorted(case_ids[i] for i in order[:n_train])
        test = sorted(case_ids[i] for i in order[n_train:])
        return {"train": train, "test": test}

    # -- solver configurations ----------------------------------------------------------------
    def _base(self, motion: MotionConfig, gust: GustConfig | None) -> SolverConfig:
        return SolverConfig(
            dx=self.dx,
            t_final=self.t_final,
            dt=self.dt,
            store_every=self.store_every,
            store_interval=self.store_interval,
            max_snapshots=self.n_snapshots,
            motion=motion,
            gust=gust,
            start="steady",
            precursor_time=self.precursor_time,
            **self.solver_options,
        )

    def gust(self, p: dict[str, float]) -> GustConfig:
        return paper_gust(p["Dy"], p["sigma"], p["y0"], p["t0"])

    def ramp(self, K: float) -> MotionConfig:
        return paper_ramp(K, self.t_ramp)

    def fixed(self, alpha_deg: float) -> MotionConfig:
        return fixed_motion(alpha_deg)

    def case_config(self, p: dict[str, float]) -> SolverConfig:
        motion = self.ramp(p["K"]) if self.family is Family.PITCH_RAMP else self.fixed(
            self.alpha_deg)
        return self._base(motion, self.gust(p))

    def ramp_only_config(self, K: float) -> SolverConfig:
        return self._base(self.ramp(K), None)

    def undisturbed_config(self, alpha_deg: float) -> SolverConfig:
        return self._base(self.fixed(alpha_deg), None)

    # -- bookkeeping --------------------------------------------------------------------------
    def replace(self, **changes: object) -> Preset:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["family"] = self.family.value
        d["ranges"] = [dataclasses.asdict(r) for r in self.ranges]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Preset:
        d = dict(d)
        d["ranges"] = tuple(ParameterRange(**r) for r in d["ranges"])
        return cls(**d)


PRESETS: dict[str, Preset] = {
    "paper": Preset(
        name="paper",
        family=Family.PITCH_RAMP,
        n_cases=100,
        seed=2025,
        dx=0.02,
        t_final=6.0,
        n_snapshots=250,
        # The paper stores every 3rd step of Δt_s ≈ 0.008, i.e. every ≈ 0.024, and 250 snapshots
        # span ≈ 6 convective times. The gust-aware stable Δt_s is up to 30× smaller, so the
        # cadence, not the step count, is what is kept: every 0.024 (the stored window is 6).
        store_interval=PAPER_STORE_INTERVAL,
        description="MISSION §1: 100 LHS cases of a pitch-up ramp (K) through a gust, Δx = 0.02, "
                    "stored every 0.024 (the paper's 3 Δt_s), first 250 snapshots",
    ),
    "fixed-alpha": Preset(
        name="fixed-alpha",
        family=Family.FIXED_ALPHA,
        n_cases=100,
        seed=2026,
        dx=0.02,
        t_final=10.0,
        n_snapshots=500,
        # 500 snapshots at a fixed cadence of 0.02 span 10 convective times (Δt_s from the
        # solver's gust-aware CFL rule).
        store_interval=0.02,
        alpha_deg=20.0,
        ramp_references=False,
        ranges=tuple(r for r in PAPER_RANGES if r.name != "K"),
        description="paper §3.2: airfoil fixed at α = 20°, same gust family, 500 snapshots "
                    "over 10 convective times",
    ),
    "small": Preset(
        name="small",
        family=Family.PITCH_RAMP,
        n_cases=3,
        seed=7,
        dx=0.024,
        t_final=0.4,
        n_snapshots=40,
        t_ramp=0.15,
        precursor_time=1.0,
        ranges=(
            ParameterRange("Dy", -1.0, 1.0, "1", "transverse gust amplitude D_y"),
            ParameterRange("sigma", 0.1, 0.13, "c", "gust width sigma_x = sigma_y"),
            ParameterRange("y0", -0.2, 0.2, "c", "gust centre height y0"),
            ParameterRange("t0", 0.1, 0.25, "c/U", "gust centre time t0"),
            ParameterRange("K", 0.5, 1.25, "1", "ramp pitch rate K = alpha_dot0 c / (2 U)"),
        ),
        # a smaller domain and crop around the airfoil; 0.9 chords of wake leave no room for the
        # far-wake buffer's bands, so vorticity is dropped at the edge (the paper's rule)
        solver_options={"domain": (-1.2, 2.4, -0.9, 0.9), "crop": (-1.0, 2.2, -0.7, 0.7), "wake": None},
        description="test preset (minutes on 2 cores): Δx = 0.024 (the coarsest the solver "
                    "accepts for the NACA 0012), small domain, 3 cases of 40 snapshots, ramp "
                    "at t = 0.15, gusts at t₀ ∈ [0.1, 0.25], fast ramps K ∈ [0.5, 1.25]",
    ),
}


def get_preset(preset: str | Preset, **overrides: object) -> Preset:
    """Look up a preset by name (or pass one through) and apply non-None overrides."""
    if isinstance(preset, Preset):
        base = preset
    else:
        try:
            base = PRESETS[preset]
        except KeyError:
            raise PresetError("preset", preset, f"one of {sorted(PRESETS)}") from None
    changes = {k: v for k, v in overrides.items() if v is not None}
    return base.replace(**changes) if changes else base
