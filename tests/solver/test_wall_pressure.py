"""Sensor Cp of the NACA 0012 (issue 17 part 3), fast tier: at α = 0 the flow, the grid and the
sensor layout are mirror-symmetric about y = 0, so the upper and lower sensors read the same Cp to
round-off (sensor k and sensor 12 − k; sensor 6, the leading edge, on the axis)."""

import numpy as np

from solver_fmu.bodies import PAPER_SENSORS
from solver_fmu.config import MotionConfig, SolverConfig
from solver_fmu.solver import Solver

# y = 0 is a node row of this grid (−0.8 + 20 · 0.04), so the grid is its own mirror image
SYMMETRIC = dict(dx=0.04, domain=(-1.2, 2.4, -0.8, 0.8), crop=(-1.0, 2.2, -0.7, 0.7), start="rest",
                 store_interval=None)


def test_sensor_layout_is_mirror_symmetric():
    fr = np.asarray(PAPER_SENSORS)
    assert np.allclose(fr + fr[::-1], 1.0, atol=1e-15)
    assert fr[5] == 0.5  # sensor 6 at the leading edge


def test_upper_and_lower_sensors_agree_to_round_off_at_zero_incidence():
    s = Solver(SolverConfig(**SYMMETRIC, motion=MotionConfig(kind="fixed"), t_final=0.5))
    s.advance(0.5)  # from rest: the boundary layers and the starting vortices have formed
    cp = s.surface_pressure()
    cl, cd = s.coefficients()
    scale = np.abs(cp).max()
    asym = np.abs(cp - cp[::-1]).max() / scale
    print(f"α = 0, t = {s.t:.3f}: Cp {np.round(cp, 4)}, max |Cp_k − Cp_12−k| / max|Cp| = {asym:.2e}, C_L = {cl:.1e}")
    assert scale > 0.5  # a real pressure distribution (stagnation at the leading edge)
    assert cp[5] == cp.max()
    assert asym < 1e-10
    assert abs(cl) < 1e-10 * cd
