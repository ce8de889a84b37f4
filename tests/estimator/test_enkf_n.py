"""The finite-size EnKF-N (estimator_fmu.enkf_n) and the innovation-based adaptive inflation.

Known answers: (1) with a large ensemble drawn from the true prior the EnKF-N is the exact
Kalman analysis (its inflation → 1: no sampling error to correct); (2) the dual estimate is the
minimum of its cost J(l); (3) on a linear-Gaussian model whose ensemble is under-dispersed by a
factor 2 in standard deviation (truth variance 4, ensemble variance 1), the innovation-based
inflation converges to ρ = 2, the factor that makes the innovation statistics consistent.
Lorenz-63 (DAPPER ``sakov2012``): DAPPER's suggested tuning lists ``EnKF_N(N=3)`` at 0.60.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimator_fmu import HMM, Dynamics, EnKF, Inflation, InitialEnsemble, Observation
from estimator_fmu.enkf_n import dual_inflation, hyperprior_coeffs

from .lorenz63 import twin_rmse


def test_enkf_n_with_a_large_true_prior_ensemble_is_the_kalman_analysis():
    rng = np.random.default_rng(0)
    B, R = np.diag([1.0, 2.0, 0.5]), 0.7
    E = np.array([1.0, -1.0, 0.5]) + rng.standard_normal((1500, 3)) @ np.sqrt(B)
    y = np.array([1.5, 0.0, 0.0])
    Ea, info = EnKF(adaptive=Inflation.ENKF_N).analysis(E, y, Observation(lambda X: X, 3, R), rng, 1)
    P = np.cov(E.T)
    K = P @ np.linalg.inv(P + R * np.eye(3))
    assert abs(info.inflation - 1.0) < 0.01
    l2 = info.inflation**2  # the exact Kalman analysis of the l-inflated ensemble
    Kl = l2 * P @ np.linalg.inv(l2 * P + R * np.eye(3))
    np.testing.assert_allclose(Ea.mean(0), E.mean(0) + Kl @ (y - E.mean(0)), atol=1e-10)
    np.testing.assert_allclose(np.cov(Ea.T), (np.eye(3) - Kl) @ (l2 * P), atol=1e-10)
    np.testing.assert_allclose(np.cov(Ea.T), (np.eye(3) - K) @ P, atol=0.03)


def test_dual_inflation_is_the_minimum_of_its_cost():
    rng = np.random.default_rng(1)
    M = 20
    for _ in range(5):
        lam = rng.uniform(0.1, 5.0, 6)
        du2 = rng.uniform(0.0, 10.0, 6) * M
        eN, cL = hyperprior_coeffs(np.concatenate([lam, np.zeros(M - 6)]), M)
        grid = np.linspace(0.05, 20.0, 400_001)
        J = (du2[None] / ((M - 1) * (1 + grid[:, None] ** 2 * lam[None]))).sum(1) + eN / grid**2 + cL * np.log(grid**2)
        assert abs(dual_inflation(lam, du2, M) - grid[np.argmin(J)]) < 1e-3


def _linear_gaussian_run(adaptive, cycles=600, seed=3):
    """x_k ~ N(0, 4 I) independent per cycle (f = 0, Q_true = 4 I) but the filter believes Q = I:
    ρ = 2 makes its forecast variance right, and its analysis error variance then is the exact
    Kalman value 4·1/(4 + 1) = 0.8 per component. n = d = 20, H = I, R = I."""
    n = 20
    rng = np.random.default_rng(seed)
    dyn = Dynamics(lambda E, t: 0.0 * E, n, 1.0)
    hmm = HMM(dyn, Observation(lambda E: E, n, 1.0), InitialEnsemble(np.zeros(n), 1.0), dt=1.0)
    enkf = EnKF(adaptive=adaptive, center_perturbations=True, rho2_variance=0.05)
    E = hmm.initial.sample(rng, 100)
    rhos, sq = [], []
    for k in range(1, cycles + 1):
        x = 2.0 * rng.standard_normal(n)
        E, info = enkf.cycle(E, x + rng.standard_normal(n), hmm, k, rng)
        rhos.append(info.inflation)
        sq.append(np.mean((E.mean(0) - x) ** 2))
    return np.array(rhos), np.array(sq)


def test_innovation_inflation_recovers_the_known_underdispersion():
    rhos, sq = _linear_gaussian_run(Inflation.INNOVATION)
    assert abs(np.mean(rhos[300:]) - 2.0) < 0.1, np.mean(rhos[300:])
    assert abs(np.mean(sq[300:]) / 0.8 - 1.0) < 0.1, np.mean(sq[300:])
    _, sq_fixed = _linear_gaussian_run(Inflation.FIXED)  # believes Q = I: weights the readings too little
    assert np.mean(sq_fixed[300:]) > 1.1 * np.mean(sq[300:])


def test_lorenz63_enkf_n_smoke():
    r = twin_rmse(N=3, inflation=1.0, cycles=300, experiments=2, seed=3, burn_in=50,
                  enkf=EnKF(adaptive=Inflation.ENKF_N))
    assert np.all(r < 0.9), r


@pytest.mark.slow
def test_lorenz63_enkf_n_matches_dapper():
    """16 runs of DAPPER's length (1000 cycles after a 64-cycle burn-in): DAPPER's published single
    run of ``EnKF_N(N=3)`` (primal form, no rotation) is 0.60; 8 runs here gave 0.617 (s.e. 0.013)."""
    r = twin_rmse(N=3, inflation=1.0, cycles=1064, experiments=16, seed=5, burn_in=64,
                  enkf=EnKF(adaptive=Inflation.ENKF_N))
    print(f"Lorenz-63 EnKF-N N = 3: mean RMSE {r.mean():.4f} (s.e. {r.std(ddof=1) / 4:.4f})")
    assert abs(r.mean() - 0.60) < 0.04, r
