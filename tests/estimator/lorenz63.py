"""Lorenz-63 twin experiment in the Sakov & Oke (2008) / DAPPER ``sakov2012`` configuration.

dt = 0.01 (RK4), all three components observed every 25 steps (0.25 time units) with
R = 2 I, x0 = (1.509, −1.531, 25.46), no model noise. As in DAPPER's ``HMM.simulate``, each
experiment draws its own truth initial condition from X0 = N(x0, 2 I) (one shared truth
trajectory would correlate the experiments and bias their mean), then its initial ensemble
from the same X0.
RMSE = time mean, after a burn-in, of the RMS over components of (analysis mean − truth).

Several independent experiments run side by side: their forecasts are stacked into one
array (the dynamics act member-wise), their analyses use :meth:`EnKF.analysis` one by one.
"""

from __future__ import annotations

import numpy as np

from estimator_fmu import EnKF, Observation, Variant

SIGMA, RHO, BETA = 10.0, 28.0, 8.0 / 3.0
X0 = np.array([1.509, -1.531, 25.46])
DT, STEPS_PER_OBS, R_VAR = 0.01, 25, 2.0


def _rhs(x, y, z):
    return SIGMA * (y - x), x * (RHO - z) - y, x * y - BETA * z


def forecast(E: np.ndarray, t: float = 0.0) -> np.ndarray:
    """25 RK4 steps of Lorenz-63 for an (M, 3) ensemble (columns x, y, z)."""
    x, y, z = (E[:, 0].copy(), E[:, 1].copy(), E[:, 2].copy())
    h = DT
    for _ in range(STEPS_PER_OBS):
        a1, b1, c1 = _rhs(x, y, z)
        a2, b2, c2 = _rhs(x + 0.5 * h * a1, y + 0.5 * h * b1, z + 0.5 * h * c1)
        a3, b3, c3 = _rhs(x + 0.5 * h * a2, y + 0.5 * h * b2, z + 0.5 * h * c2)
        a4, b4, c4 = _rhs(x + h * a3, y + h * b3, z + h * c3)
        x = x + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        y = y + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4)
        z = z + h / 6.0 * (c1 + 2 * c2 + 2 * c3 + c4)
    return np.stack([x, y, z], axis=1)


def twin_rmse(N: int, inflation: float, cycles: int, experiments: int, seed: int,
              burn_in: int = 100, center: bool = True, enkf: EnKF | None = None) -> np.ndarray:
    """Long-run analysis RMSE of the perturbed-observation EnKF (or of ``enkf``, e.g. the
    EnKF-N), one value per experiment."""
    rng = np.random.default_rng(seed)
    rngs = [np.random.default_rng(s) for s in rng.integers(2**32, size=experiments)]
    obs = Observation(lambda E: E, 3, R_VAR)
    if enkf is None:
        enkf = EnKF(variant=Variant.SENKF, inflation=inflation, center_perturbations=center)
    truth = np.array([X0 + np.sqrt(2.0) * r.standard_normal(3) for r in rngs])
    E = np.concatenate([X0 + np.sqrt(2.0) * r.standard_normal((N, 3)) for r in rngs])
    sq = np.zeros(experiments)
    for k in range(1, cycles + 1):
        truth = forecast(truth)
        E = forecast(E)
        for j, r in enumerate(rngs):
            y = truth[j] + np.sqrt(R_VAR) * r.standard_normal(3)
            Ej, _ = enkf.analysis(E[j * N:(j + 1) * N], y, obs, r, k)
            E[j * N:(j + 1) * N] = Ej
            if k > burn_in:
                sq[j] += np.sqrt(np.mean((Ej.mean(0) - truth[j]) ** 2))
    return sq / (cycles - burn_in)
