"""The time-step rule: the stability bound of the explicit stages, the gust-speed bound it relies on,
and time convergence at the default step."""

import dataclasses
import math

import numpy as np
import pytest

from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.run import steady_state
from solver_fmu.solver import Solver
from solver_fmu.timestep import ADVECTIVE_LIMIT, amplification, gust_speed, time_step


def test_amplification_has_the_rk3_limit_without_viscosity():
    s3 = math.sqrt(3.0)
    assert amplification(0.0, 0.0, 0.0) == pytest.approx(1.0, abs=1e-15)
    assert amplification(0.999 * s3, 0.0, 0.0) <= 1.0 + 1e-12
    assert amplification(1.01 * s3, 0.0, 0.0) > 1.0
    # diagonal flow: the bound is on |u| + |v|
    assert amplification(0.499 * s3, 0.499 * s3, 0.0) <= 1.0 + 1e-12
    assert amplification(0.51 * s3, 0.51 * s3, 0.0) > 1.0


def test_viscosity_stabilises_steps_beyond_the_inviscid_limit():
    # cell Reynolds number u·Δx/ν = cfl/a = 4 (a cylinder shoulder at Δt = 0.02): damped
    assert amplification(2.0, 0.0, 0.5) <= 1.0 + 1e-12  # (the mean mode keeps 1)
    # ... but not at a high cell Reynolds number
    assert amplification(2.0, 0.0, 0.01) > 1.0


def test_gust_speed_bound_is_linear_for_weak_gusts_and_jet_limited_for_strong_ones():
    """A weak gust is in the linear (Stokes) regime: the bound is proportional to |D| and equals
    the linear impulse bound |D|/(2πσ_xσ_y). A strong, narrow one is jet-limited: the bound
    grows as |D|^{1/2} and lies far below the linear bound."""
    base = SolverConfig(store_interval=None)  # the constant rule
    weak = base.replace(gust=GustConfig(Dx=0.02, Dy=0.0, sigma_x=0.2, sigma_y=0.2))
    strong = base.replace(gust=GustConfig(Dy=2.0, sigma_x=0.05, sigma_y=0.05))

    def doubled(cfg):
        return cfg.replace(gust=dataclasses.replace(cfg.gust, Dx=2 * cfg.gust.Dx, Dy=2 * cfg.gust.Dy))

    def linear(cfg):
        g = cfg.gust
        return 0.5 * math.hypot(g.Dx, g.Dy) / (math.pi * g.sigma_x * g.sigma_y)

    assert gust_speed(weak) == pytest.approx(linear(weak), rel=1e-12)
    assert gust_speed(doubled(weak)) == pytest.approx(2.0 * gust_speed(weak), rel=1e-12)
    assert gust_speed(doubled(strong)) == pytest.approx(math.sqrt(2.0) * gust_speed(strong), rel=1e-12)
    assert gust_speed(strong) < 0.2 * linear(strong)
    assert gust_speed(strong) > gust_speed(weak) > 0.0
    assert gust_speed(base) == 0.0
    assert time_step(strong) < time_step(weak) <= time_step(base)


@pytest.mark.slow
@pytest.mark.parametrize("Dy", [0.0, 2.0])
def test_gust_speed_bound_holds_at_the_strongest_corner_of_the_paper_range(Dy):
    """σ = 0.05 (the smallest paper width) at |D| = 2 and 2.83: measured peak speed below the
    bound used by the time-step rule, and the default step inside the stability limit."""
    from bench.studies import peak_gust_speed  # the calibration study's own measurement

    m = peak_gust_speed(0.05, Dy, t0=0.3, t_end=0.6)
    peak, bound = m["peak_speed"], m["bound"]
    print(f"σ = 0.05, D_y = {Dy}: peak speed {peak:.2f} vs bound {bound:.2f}; "
          f"(|u| + |v|)Δt/Δx = {m['peak_advective_cfl']:.3f}")
    assert peak <= bound
    assert m["peak_advective_cfl"] < ADVECTIVE_LIMIT


@pytest.mark.slow
def test_default_time_step_is_converged_for_a_fast_ramp_with_a_strong_gust():
    """Halving the default Δt changes C_L and C_D by under 0.5 % of their largest magnitude and Cp by
    under 1 % of the largest |Cp| (K = 1 ramp + D_y = −2 gust, Δt = 0.00143 vs 0.000714, with the
    weighted, extrapolated force: C_L 0.20 %, C_D 0.24 %, Cp 0.20 %; docs/journal/2026-12-15-timestep.md)."""
    cfg = SolverConfig(motion=MotionConfig(kind="ramp", K=1.0, t_ramp=0.2),
                       gust=GustConfig(Dy=-2.0, sigma_x=0.1, sigma_y=0.1, y0=0.1, t0=0.4), t_final=0.9,
                       store_interval=None)
    dt = 0.05 / math.ceil(0.05 / time_step(cfg))  # the default rule, rounded down to divide the sampling
    runs = []
    for step in (dt, dt / 2):
        omega0, force0 = steady_state(cfg)
        s = Solver(cfg.replace(dt=step), initial_vorticity=omega0)
        s.force_points = force0
        rec = []
        for t in np.arange(1, 19) * 0.05:
            s.advance(t)
            rec.append((*s.coefficients(), *s.surface_pressure()))
        runs.append(np.array(rec))
    a, b = runs
    diff = np.abs(a - b).max(axis=0)
    rel_cl, rel_cd = diff[0] / np.abs(b[:, 0]).max(), diff[1] / np.abs(b[:, 1]).max()
    rel_cp = diff[2:].max() / np.abs(b[:, 2:]).max()  # against the largest |Cp| over the sensors
    print(f"Δt = {dt:.5f} vs Δt/2: max differences / max |value|: C_L {rel_cl:.5f}, C_D {rel_cd:.5f}, "
          f"Cp {rel_cp:.5f} (per sensor {np.round(diff[2:] / np.abs(b[:, 2:]).max(axis=0), 4)})")
    assert max(rel_cl, rel_cd) < 0.005
    assert rel_cp < 0.01
