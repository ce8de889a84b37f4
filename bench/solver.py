"""Solver benchmark: set-up time, wall time per step and per convective time, the share of time
per stage, peak memory, and the full 6-unit paper case at Δx = 0.02 (ramp + gust) extrapolated
from a measured window (``--full`` runs it whole). The baseline is one plain scipy.fft zero-padded
convolution of the same grid (the solver's Poisson solve before it moved to planned FFTW
transforms), timed in the same process: per-step cost is also given in baseline convolutions, a
ratio that survives a noisy, shared machine and compares across versions.

    python -m bench.solver [--window 0.3] [--full]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from collections import defaultdict

import numpy as np

from solver_fmu.cases import FIG4 as FIG4_CASE
from solver_fmu.config import MotionConfig, SolverConfig
from solver_fmu.run import steady_state
from solver_fmu.solver import Solver
from solver_fmu.stepper import System

FIG4 = FIG4_CASE(store_interval=None)  # stored every 3 steps, as in the earlier measurements


def _instrument(solver: Solver) -> dict:
    spent: dict = defaultdict(float)

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            spent[name] += time.perf_counter() - t0
            return out
        return wrapper

    step = solver.current_step  # the case's one Δt (store_interval None: fixed steps)
    sys_ = step.system
    step.system = System(
        timed("heat kernel", sys_.heat), timed("LGF Poisson (FFT)", sys_.streamfunction),
        timed("advection + gust (rhs)", sys_.rhs), timed("no-slip constraint (Schur/CG)", sys_.constrain),
        timed("surface-force corrections (patch heat, compact Poisson)", sys_.heat_compact),
        timed("surface-force corrections (patch heat, compact Poisson)", sys_.streamfunction_compact), sys_.mask,
        sys_.end_of_step)
    return spent


def _median_time(fn, repeats: int = 20) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _poisson_baseline(solver: Solver) -> tuple[float, float]:
    """(the solver's Poisson solve, a plain scipy.fft zero-padded convolution of the same grid):
    the second is the fixed yardstick that per-step costs are expressed in."""
    import scipy.fft as sfft

    w = np.random.default_rng(0).standard_normal(solver.omega.shape)
    nx, ny = w.shape
    shape = (sfft.next_fast_len(2 * nx - 1, real=True), sfft.next_fast_len(2 * ny - 1, real=True))
    sym = np.random.default_rng(1).standard_normal((shape[0], shape[1] // 2 + 1))

    def plain() -> np.ndarray:
        return sfft.irfft2(sym * sfft.rfft2(w, s=shape), s=shape)[:nx, :ny]

    return _median_time(lambda: solver.assembly.poisson.solve(w)), _median_time(plain)


def measure(cfg: SolverConfig, t_start: float, window: float) -> dict:
    t0 = time.perf_counter()
    omega0, force0 = steady_state(cfg)
    t1 = time.perf_counter()
    solver = Solver(cfg, initial_vorticity=omega0)
    solver.force_points = force0
    t2 = time.perf_counter()
    solver.step()  # the first step also loads the compiled kernels (numba cache)
    first_step = time.perf_counter() - t2
    poisson, baseline = _poisson_baseline(solver)
    solver.advance(max(t_start, solver.t))  # march to the interesting part (gust, ramp) untimed
    spent = _instrument(solver)
    n0, w0 = solver.step_index, time.perf_counter()
    solver.advance(t_start + window)
    wall = time.perf_counter() - w0
    steps = solver.step_index - n0
    per_step = wall / max(steps, 1)
    total_steps_6 = int(np.floor(6.0 / solver.dt + 1e-9))
    return {
        "dt": solver.dt,
        "grid": [solver.grid.nx, solver.grid.ny],
        "precursor_s_(cached_after_first_run)": t1 - t0,
        "setup_s": t2 - t1,
        "first_step_s_(loads_compiled_kernels)": first_step,
        "window": [t_start, t_start + window],
        "steps_measured": steps,
        "wall_per_step_ms": 1e3 * per_step,
        "wall_per_convective_time_s": per_step / solver.dt,
        "full_6_unit_case_s_extrapolated": per_step * total_steps_6 + (t2 - t1) + first_step,
        "steps_for_6_units": total_steps_6,
        "poisson_solve_ms": 1e3 * poisson,
        "baseline_scipy_fft_convolution_ms": 1e3 * baseline,
        "step_in_baseline_convolutions": per_step / baseline,
        "stage_share": {k: v / wall for k, v in sorted(spent.items(), key=lambda kv: -kv[1])},
        "schur_reference_builds": solver.schur_builds,
        "peak_rss_MiB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def run(window: float = 0.3, full: bool = False) -> dict:
    out = {
        # the fixed airfoil's step is 10× the Fig. 4 case's (no gust, no pitch rate): time as many steps
        "fixed_airfoil_no_gust": measure(SolverConfig(motion=MotionConfig(kind="fixed"), store_interval=None),
                                         0.0, 10 * window),
        "fig4_ramp_plus_gust_dx0.02": measure(FIG4, 1.0, window),
    }
    if full:
        from solver_fmu.run import simulate

        t0 = time.perf_counter()
        simulate(FIG4)
        out["fig4_full_6_units_measured_s"] = time.perf_counter() - t0
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--window", type=float, default=0.3)
    parser.add_argument("--full", action="store_true")
    a = parser.parse_args()
    print(json.dumps(run(a.window, a.full), indent=2))
