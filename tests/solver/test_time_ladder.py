"""The Δt ladder (issue 16 §2): per storage interval Δt = T/k, snapshots exactly on the storage
grid, the gust's look-ahead, tables cached per k, a fixed ``dt`` that must divide the interval,
and a case started "steady" that is steady from its first snapshot."""

import math

import numpy as np
import pytest

from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.errors import ConfigError
from solver_fmu.run import simulate
from solver_fmu.solver import Solver
from solver_fmu.timestep import TimeStepLadder, body_radius, time_step

# wake None: these tests are of the Δt ladder; in this domain (0.9 chords of wake) the far-wake buffer's
# transfers alone move the steady C_D by 7e-4 and Cp by 4e-3 (docs/journal/2026-12-15-wake.md), above their 5e-4
COARSE = dict(dx=0.04, domain=(-1.2, 2.4, -0.9, 0.9), crop=(-1.0, 2.2, -0.7, 0.7), wake=None)
GUST = GustConfig(Dy=-1.0, sigma_x=0.15, sigma_y=0.15, x0=-0.6, y0=-0.1, t0=0.5)


def test_a_fixed_dt_must_divide_the_storage_interval():
    SolverConfig(dt=0.004, store_interval=0.024)  # k = 6
    with pytest.raises(ConfigError, match="dt = 0.005: expected a step that divides store_interval"):
        SolverConfig(dt=0.005, store_interval=0.024)


def test_the_ladder_looks_ahead_to_the_gust_and_relaxes_after_it():
    cfg = SolverConfig(motion=MotionConfig(kind="fixed"), store_interval=0.024,
                       gust=GustConfig(Dy=-1.92, sigma_x=0.15, sigma_y=0.15, y0=-0.12, t0=1.0))
    ladder = TimeStepLadder(cfg, body_radius(cfg), lambda t: 0.0)
    k_gust = math.ceil(0.024 / ladder.gust_dt - 1e-9)
    assert ladder.k(0.0, 2.0) < k_gust  # undisturbed flow: large steps
    assert ladder.k(0.7 - 0.03, 2.0) == k_gust  # the next interval meets the forcing: small already
    assert ladder.k(1.0, 2.0) == k_gust
    assert ladder.k(1.4, 15.0) > ladder.k(1.4, 5.0) > ladder.k(1.4, 2.0)  # after it: the measured speed
    assert time_step(cfg) == pytest.approx(0.024 / k_gust)  # the constant step: the gust rule on the ladder


def test_snapshots_land_exactly_on_the_storage_grid_and_the_steps_follow_the_flow():
    cfg = SolverConfig(**COARSE, motion=MotionConfig(K=0.1, t_ramp=0.2), gust=GUST, t_final=0.6,
                       store_interval=0.024, start="rest")
    r = simulate(cfg)
    n = np.arange(len(r.t))
    assert len(r.t) == 26 and np.array_equal(r.t, n * 0.024)  # exactly nT, the run's full length
    ks = [k for k, count in r.timings["k_history"] for _ in range(count)]
    assert len(ks) == 25 and sum(ks) == r.timings["steps"]
    assert max(ks) > min(ks)  # small steps through the gust, larger ones elsewhere
    assert r.timings["max_cfl"] < math.sqrt(3.0)


def test_advance_lands_on_the_storage_grid_and_reuses_the_tables_of_each_k():
    cfg = SolverConfig(**COARSE, motion=MotionConfig(kind="fixed"), gust=GUST, store_interval=0.024, start="rest")
    s = Solver(cfg)
    for n in range(1, 21):
        s.advance(n * 0.024)
        assert s.t == n * 0.024
    assert len(s.steps) == len(set(s.k_history)) > 1  # one table set per k, built once
    assert s.step_index == sum(s.k_history)
    s.advance(s.t + 0.3 * s.dt)  # off the grid: the last step at or before it
    assert s.t == 20 * 0.024


@pytest.mark.parametrize("fixed_dt", [False, True])
def test_a_fixed_body_started_steady_is_steady_from_its_first_snapshot(fixed_dt):
    """C_D and every Cp constant to 0.05 % (of the value; of max(|Cp|, 0.1) for Cp) from t = 0
    on, at the step the rule picks and at a fixed step (half the precursor's): the precursor is
    relaxed at the case's Δt."""
    base = SolverConfig(**COARSE, motion=MotionConfig(kind="fixed"), precursor_time=12.0, t_final=0.48,
                        store_interval=0.048)
    cfg = base.replace(dt=time_step(base) / 2) if fixed_dt else base  # the precursor's rule: time_step(base)
    r = simulate(cfg)
    cd_dev = np.abs(r.cd - r.cd[0]).max() / abs(r.cd[0])
    cp_dev = (np.abs(r.cp - r.cp[0]) / np.maximum(np.abs(r.cp[0]), 0.1)).max()
    print(f"steady start (fixed dt: {fixed_dt}): C_D drift {cd_dev:.2e}, Cp drift {cp_dev:.2e}")
    assert cd_dev < 5e-4
    assert cp_dev < 5e-4


def test_steady_loads_do_not_depend_on_the_time_step():
    """The recorded force is the step's b̃-weighted multiplier: the steady C_D and Cp at a step
    four times the other's agree to 0.1 % (the last stage's multiplier alone: 5 % at the paper's
    grid, docs/journal/2026-12-15-timestep.md)."""
    base = SolverConfig(**COARSE, motion=MotionConfig(kind="fixed"), precursor_time=12.0, t_final=0.24,
                        store_interval=0.048)
    dt = time_step(base)
    a, b = (simulate(base.replace(dt=step)) for step in (dt, dt / 4))
    assert abs(a.cd[-1] - b.cd[-1]) < 1e-3 * abs(b.cd[-1])
    assert (np.abs(a.cp[-1] - b.cp[-1]) / np.maximum(np.abs(b.cp[-1]), 0.1)).max() < 5e-3


def test_the_recorded_force_of_a_pitching_body_does_not_lag_the_step():
    """The step's weighted force belongs to its midpoint; the force at t + Δt is extrapolated from
    two midpoints. A K = 0.5 ramp (coarse grid) at Δt = 0.016 against 0.004: C_L within 1.5 % (RMS
    over the largest |C_L|; measured 1.0 %, and 2.2 % with the midpoint force itself)."""
    base = SolverConfig(**COARSE, motion=MotionConfig(K=0.5, t_ramp=0.2), precursor_time=12.0, t_final=0.96,
                        store_interval=0.048)
    a, b = (simulate(base.replace(dt=step)) for step in (0.016, 0.004))
    err = np.sqrt(np.mean((a.cl - b.cl) ** 2)) / np.abs(b.cl).max()
    print(f"C_L at Δt = 0.016 against 0.004: {err:.4f}")
    assert err < 0.015
