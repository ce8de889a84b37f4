"""Grid-convergence report (issue verification item 6; run: ``python -m bench.convergence``):
grid convergence of the full problem (pitch-up ramps, with and without a
gust) at Δx = 0.04, 0.02, 0.01 on a shortened window. The observed order of C_L(t) is
p = log₂(‖C_L,0.04 − C_L,0.02‖ / ‖C_L,0.02 − C_L,0.01‖) over the common snapshot times (immersed-
boundary loads are expected to converge at first order or better)."""

import argparse
import json

import numpy as np

from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.run import simulate

T_STORE = 0.02  # common snapshot cadence on every grid


def observed_order(motion: MotionConfig, gust: GustConfig | None, t_final: float,
                   grids=(0.04, 0.02, 0.01)) -> tuple[float, list[float]]:
    curves = []
    for dx in grids:
        cfg = SolverConfig(dx=dx, motion=motion, gust=gust, t_final=t_final, precursor_time=2.0,
                           store_interval=None, dt=None)
        r = simulate(cfg)
        t_common = np.arange(0.0, t_final - 1e-9, T_STORE)
        curves.append(np.interp(t_common, r.t, r.cl))
    d1 = np.linalg.norm(curves[0] - curves[1])
    d2 = np.linalg.norm(curves[1] - curves[2])
    return float(np.log2(d1 / d2)), [d1, d2]


GUST = GustConfig(Dy=0.5, sigma_x=0.15, sigma_y=0.15, x0=-0.6, t0=0.15)
CASES = {
    "K1.25_no_gust": (MotionConfig(K=1.25, t_ramp=0.2), None, 0.8),
    "K0.125_no_gust": (MotionConfig(K=0.125, t_ramp=0.2), None, 0.8),
    "K1.25_gust": (MotionConfig(K=1.25, t_ramp=0.2), GUST, 0.6),
    "K0.125_gust": (MotionConfig(K=0.125, t_ramp=0.2), GUST, 0.6),
}


def run(cases: list[str] | None = None) -> dict:
    out = {}
    for name in cases or list(CASES):
        motion, gust, t_final = CASES[name]
        p, diffs = observed_order(motion, gust, t_final)
        out[name] = {"observed_order_CL": p, "diff_0.04_0.02": diffs[0], "diff_0.02_0.01": diffs[1]}
        print(name, out[name], flush=True)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", nargs="*", choices=list(CASES))
    print(json.dumps(run(parser.parse_args().cases), indent=2))
