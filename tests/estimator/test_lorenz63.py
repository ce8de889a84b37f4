"""Lorenz-63 twin experiment, Sakov & Oke 2008 / DAPPER ``sakov2012`` configuration.

Our analysis is algebraically DAPPER's PertObs: perturbations centred *and* rescaled by
√(M/(M−1)) (DAPPER's ``mean0``), y − D − h(E), K = AᵀY (YᵀY + (N−1)R)⁻¹, inflation of the
analysis anomalies; each experiment draws its own truth from X0 as DAPPER's ``simulate`` does.

Reference: DAPPER 1.7.1, ``EnKF('PertObs', N=10, infl=1.04)``, 10 000 cycles: 0.678 ± 0.029
for one run; mean of 16 seeds 0.677 (s.e. 0.007), single runs 0.64–0.74. The published
"suggested tuning" figures (0.65 at N = 10, 0.56 at N = 100) are single 1000-cycle runs.

Measured here (docs/journal/2026-12-15-estimator-verification.md): N = 10, ρ = 1.04, 16 experiments × 10 000
cycles: 0.683 (s.e. 0.009, seed 1) and 0.688 (s.e. 0.010, seed 2); without the rescaling
(centring only, the old defect) 0.741 and 0.722, which the 0.02 band rejects.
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
def test_lorenz63_N10_long_run_rmse_matches_dapper():
    """Mean over 16 experiments of 10 000 cycles within 0.02 of DAPPER's 16-seed mean 0.677
    (≈ 50 s on one core). Centred perturbations without the √(M/(M−1)) rescaling give
    0.741 here and fail it."""
    r = twin_rmse(N=10, inflation=1.04, cycles=10_000, experiments=16, seed=1)
    print(f"Lorenz-63 N = 10, infl 1.04: mean RMSE {r.mean():.4f} (s.e. {r.std(ddof=1) / 4:.4f}), "
          f"runs {r.min():.3f}–{r.max():.3f}")
    assert abs(r.mean() - 0.677) < 0.02, r


@pytest.mark.slow
def test_lorenz63_N10_dapper_length_runs_bracket_published_value():
    """32 runs of DAPPER's length (1000 cycles after a 64-cycle burn-in = 4·Tplot): the
    published 0.65 lies between the 25 % and 75 % quantiles of their RMSEs."""
    r = twin_rmse(N=10, inflation=1.04, cycles=1064, experiments=32, seed=5, burn_in=64)
    q25, q75 = np.quantile(r, [0.25, 0.75])
    assert q25 <= 0.65 <= q75, (q25, q75)
