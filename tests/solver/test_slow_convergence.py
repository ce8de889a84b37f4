"""Verification 6: grid convergence of the full problem (pitch-up ramps, with and without a
gust) at Δx = 0.04, 0.02, 0.01 on a shortened window. The observed order of C_L(t) is
p = log₂(‖C_L,0.04 − C_L,0.02‖ / ‖C_L,0.02 − C_L,0.01‖) over the common snapshot times (immersed-
boundary loads are expected to converge at first order or better)."""

import numpy as np
import pytest

from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.run import simulate

pytestmark = pytest.mark.slow

T_STORE = 0.02  # common snapshot cadence on every grid


def observed_order(motion: MotionConfig, gust: GustConfig | None, t_final: float) -> tuple[float, list[float]]:
    curves = []
    for dx in (0.04, 0.02, 0.01):
        cfg = SolverConfig(dx=dx, motion=motion, gust=gust, t_final=t_final, precursor_time=2.0,
                           store_interval=None, dt=None)
        r = simulate(cfg)
        t_common = np.arange(0.0, t_final - 1e-9, T_STORE)
        curves.append(np.interp(t_common, r.t, r.cl))
    d1 = np.linalg.norm(curves[0] - curves[1])
    d2 = np.linalg.norm(curves[1] - curves[2])
    return float(np.log2(d1 / d2)), [d1, d2]


CASES = {
    "K1.25_no_gust": (MotionConfig(K=1.25, t_ramp=0.2), None, 0.8),
    "K0.125_no_gust": (MotionConfig(K=0.125, t_ramp=0.2), None, 0.8),
    "K1.25_gust": (MotionConfig(K=1.25, t_ramp=0.2), GustConfig(Dy=0.5, sigma_x=0.15, sigma_y=0.15, x0=-0.6, t0=0.15), 0.6),
    "K0.125_gust": (MotionConfig(K=0.125, t_ramp=0.2), GustConfig(Dy=0.5, sigma_x=0.15, sigma_y=0.15, x0=-0.6, t0=0.15), 0.6),
}


@pytest.mark.parametrize("name", list(CASES))
def test_lift_converges_under_grid_refinement(name):
    motion, gust, t_final = CASES[name]
    p, diffs = observed_order(motion, gust, t_final)
    print(f"{name}: observed order of C_L(t) = {p:.2f} (successive differences {diffs[0]:.4g}, {diffs[1]:.4g})")
    assert diffs[1] < diffs[0]
    assert p > 0.7
