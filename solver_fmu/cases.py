"""The paper's named cases, defined once: the CLI (``--case``), the response decomposition, the
benchmarks and the slow tests all take them from here.

The gust family (MISSION §1) has D_x = 2, x₀ = −0.8, σ_t = 0.1 fixed and σ_x = σ_y = σ; the ramp
is Eldredge's 0 → 30° (Δα = π/6, a_s = 11) starting at t_ramp. Each case is a
:class:`NamedCase`; calling it gives its :class:`SolverConfig` (keyword arguments override any
SolverConfig field, e.g. ``FIG4(dx=0.024, t_final=1.0)``), and :meth:`NamedCase.gust_only` /
:meth:`NamedCase.ramp_only` give the components of the decomposition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import PAPER_STORE_INTERVAL, GustConfig, MotionConfig, MotionKind, SolverConfig

#: Fixed gust values of the paper's family.
GUST_DX, GUST_X0, GUST_SIGMA_T = 2.0, -0.8, 0.1
#: x (c, inertial frame) of the paper's vertical vorticity slices (MISSION §3, §5.3): "pressure + 1
#: slice" observes the first, "pressure + 3 slices" all three; each slice is the crop column nearest
#: to its x (``estimator_fmu.observations.slice_mask``), all rows. The solver FMU outputs these.
SLICE_X = (-0.3, 0.5, 1.1)


def paper_gust(Dy: float, sigma: float, y0: float, t0: float) -> GustConfig:
    """A gust of the paper's family."""
    return GustConfig(Dx=GUST_DX, Dy=Dy, sigma_x=sigma, sigma_y=sigma, sigma_t=GUST_SIGMA_T, x0=GUST_X0,
                      y0=y0, t0=t0)


def paper_ramp(K: float, t_ramp: float = 1.0, alpha0: float = 0.0) -> MotionConfig:
    """Eldredge's pitch-up ramp α₀ → α₀ + 30° at pitch rate K, starting at ``t_ramp``."""
    return MotionConfig(kind=MotionKind.RAMP, alpha0=alpha0, delta_alpha=math.pi / 6, t_ramp=t_ramp, K=K,
                        a_s=11.0)


def fixed(alpha_deg: float) -> MotionConfig:
    return MotionConfig(kind=MotionKind.FIXED, alpha0=math.radians(alpha_deg))


@dataclass(frozen=True)
class NamedCase:
    """One named case: its motion, its gust and what it reproduces."""

    name: str
    description: str
    motion: MotionConfig
    gust: GustConfig | None
    params: dict

    def __call__(self, **overrides: object) -> SolverConfig:
        """The case's SolverConfig (paper defaults, snapshots at the paper cadence)."""
        fields = {"motion": self.motion, "gust": self.gust, "store_interval": PAPER_STORE_INTERVAL}
        fields.update(overrides)
        return SolverConfig(**fields)

    def gust_only(self, **overrides: object) -> SolverConfig:
        """The same gust with the airfoil held at the ramp's starting angle."""
        motion = MotionConfig(kind=MotionKind.FIXED, alpha0=self.motion.alpha0, pivot=self.motion.pivot)
        return self(**{"motion": motion, **overrides})

    def ramp_only(self, **overrides: object) -> SolverConfig:
        """The same motion without the gust."""
        return self(**{"gust": None, **overrides})


def _ramp_case(name: str, description: str, K: float, Dy: float, sigma: float, y0: float, t0: float,
               t_ramp: float = 1.0) -> NamedCase:
    return NamedCase(name, description, paper_ramp(K, t_ramp), paper_gust(Dy, sigma, y0, t0),
                     {"K": K, "Dy": Dy, "sigma": sigma, "y0": y0, "t0": t0, "t_ramp": t_ramp})


FIG4 = _ramp_case("fig4", "paper Fig. 4 / MISSION §5.1: K = 0.125 ramp + gust D_y = −1.92, σ = 0.15, "
                  "y₀ = −0.12, t₀ = 1 (the response decomposition)", 0.125, -1.92, 0.15, -0.12, 1.0)
FIG5 = _ramp_case("fig5", "paper Fig. 5: K = 1.125 ramp + gust D_y = 0.58, σ = 0.08, y₀ = 0.07, t₀ = 0.5",
                  1.125, 0.58, 0.08, 0.07, 0.5)
SLICES = _ramp_case("slices", "paper's vorticity-slice study: K = 1.0 ramp + gust D_y = 0.26, σ = 0.1, "
                    "y₀ = −0.23, t₀ = 1.8", 1.0, 0.26, 0.1, -0.23, 1.8)
SHADOW = NamedCase("shadow", "paper §3.2 shadow study: fixed α = 20°, gust D_y = −0.58, σ = 0.18, y₀ = −0.16, "
                   "t₀ = 0.9", fixed(20.0), paper_gust(-0.58, 0.18, -0.16, 0.9),
                   {"alpha_deg": 20.0, "Dy": -0.58, "sigma": 0.18, "y0": -0.16, "t0": 0.9})

#: name → case (the CLI's ``--case`` choices besides ``default``).
CASES: dict[str, NamedCase] = {c.name: c for c in (FIG4, FIG5, SLICES, SHADOW)}

#: The response decomposition (paper §3.1.1, Fig. 4; MISSION §5.1), one definition for the
#: experiment (``orchestration.experiments.decomposition``) and the dataset factory's
#: ``decompose``: the FIG4 case's gust alone (α held at α₀), its ramp alone, and both.
DECOMPOSITION: dict[str, str] = {"gust_only": "gust only, airfoil fixed at α₀", "ramp_only": "ramp only, no gust",
                                 "combined": "ramp and gust"}
#: The paper's instants t₁…t₄ of the decomposition's vorticity panels (Fig. 4).
DECOMPOSITION_INSTANTS = (1.1, 1.8, 2.8, 3.1)


def decomposition(**overrides: object) -> dict[str, SolverConfig]:
    """name → SolverConfig of the decomposition's runs (:data:`DECOMPOSITION`), with the same
    SolverConfig ``overrides`` for all three."""
    runs = {"gust_only": FIG4.gust_only(**overrides), "ramp_only": FIG4.ramp_only(**overrides),
            "combined": FIG4(**overrides)}
    return {name: runs[name] for name in DECOMPOSITION}
