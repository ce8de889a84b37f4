"""Lorenz-63 twin experiment, Sakov & Oke 2008 / DAPPER ``sakov2012`` configuration.

Reference figures (DAPPER ``dapper/mods/Lorenz63/sakov2012.py``, "suggested tuning", one run
of KObs = 1000 analysis cycles each): ``EnKF('PertObs', N=10, infl=1.04)`` → rmse.a 0.65 and
``EnKF('PertObs', N=100, infl=1.01)`` → 0.56. Our analysis is algebraically DAPPER's PertObs
(centred perturbations, y − D − h(E), K = AᵀY (YᵀY + (N−1)R)⁻¹, inflation of the analysis
anomalies).

Findings (8 independent experiments × 10 000 cycles, 100-cycle burn-in):
* N = 100, infl 1.01: 0.558 ± 0.003 (s.e.) — reproduces 0.56.
* N = 10, infl 1.04: 0.72 ± 0.02 — the long-run mean does **not** reproduce 0.65. At N = 10
  the filter has intermittent divergence episodes; single 1000-cycle runs spread from 0.55
  to 1.4 (median ≈ 0.73), and 0.65 lies inside their interquartile range, i.e. DAPPER's
  figure is a plausible single short run, not a long-run mean. The long-run test is kept at
  the published tolerance and marked xfail; the short-run test checks the distributional
  statement.
"""

from __future__ import annotations

import numpy as np
import pytest

from .lorenz63 import twin_rmse


def test_lorenz63_smoke_short_run():
    """Fast tier: a short N = 100 run beats the observation error √2 by far."""
    r = twin_rmse(N=100, inflation=1.01, cycles=300, experiments=2, seed=3, burn_in=50)
    assert np.all(r < 0.8), r


@pytest.mark.slow
def test_lorenz63_N100_long_run_rmse():
    r = twin_rmse(N=100, inflation=1.01, cycles=10_000, experiments=8, seed=1)
    assert abs(r.mean() - 0.56) < 0.03, r


@pytest.mark.slow
@pytest.mark.xfail(strict=False, reason="long-run N=10 RMSE measured 0.72 ± 0.02, not 0.65: "
                   "see module docstring (DAPPER's 0.65 is a single 1000-cycle run)")
def test_lorenz63_N10_long_run_rmse():
    r = twin_rmse(N=10, inflation=1.04, cycles=10_000, experiments=8, seed=1)
    assert abs(r.mean() - 0.65) < 0.03, r


@pytest.mark.slow
def test_lorenz63_N10_dapper_length_runs_bracket_published_value():
    """32 runs of DAPPER's length (1000 cycles after a 64-cycle burn-in = 4·Tplot): the
    published 0.65 lies between the 25 % and 75 % quantiles of their RMSEs."""
    r = twin_rmse(N=10, inflation=1.04, cycles=1064, experiments=32, seed=5, burn_in=64)
    q25, q75 = np.quantile(r, [0.25, 0.75])
    assert q25 <= 0.65 <= q75, (q25, q75)
