"""The C analysis and session equal the Python EnKF (estimator_fmu/filters.py) and OnlineEstimator
(estimator_fmu/fmu/session.py) to 1e-9 when both are fed the same standard normals (the test hook:
a generator stand-in that hands Python the C's Philox draws); the Gramian rank equals
estimator_fmu.observability's effective rank on the sensors used."""

import numpy as np
import pytest

from estimator_fmu.artifact import load_model
from estimator_fmu.filters import EnKF, Variant
from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
from estimator_fmu.models import Covariance, Observation
from estimator_fmu.observability import (
    CasadiJacobian,
    effective_rank,
    ensemble_cov_sqrt,
    gramians,
    spectrum,
    whitened_jacobians,
)

from .conftest import SHIPPED, TINY


class Feed:
    """A numpy Generator stand-in whose standard_normal hands out given arrays in order."""

    def __init__(self):
        self.queue: list[np.ndarray] = []

    def standard_normal(self, shape):
        z = self.queue.pop(0)
        assert z.shape == tuple(shape), (z.shape, shape)
        return z.copy()


def _case(M, n, d=11, seed=0):
    rng = np.random.default_rng(seed)
    E = rng.standard_normal((M, n))
    Y = E @ rng.standard_normal((n, d)) + 0.1 * np.tanh(E[:, :1]) + 0.05 * rng.standard_normal((M, d))
    y = Y.mean(0) + 0.3 * rng.standard_normal(d)
    R = 10 ** rng.uniform(-3, -1, d)
    return E, Y, y, R, rng


@pytest.mark.parametrize("variant,M,missing,inflation,center", [
    ("senkf", 40, (), 1.0, False), ("senkf", 40, (2, 7), 1.05, True), ("es", 40, (0,), 1.0, False),
    ("es", 40, (), 1.1, True), ("auto", 8, (3,), 1.0, False),
    ("auto", 40, (1, 2, 3, 4, 5, 6, 7, 8, 9, 10), 1.0, False)])
def test_analysis_equals_python_enkf(core_for, variant, M, missing, inflation, center):
    core = core_for(TINY)
    E, Y, y, R, rng = _case(M, 5)
    y[list(missing)] = np.nan
    du = 11 - len(missing)
    Z = rng.standard_normal((M, du))
    feed = Feed()
    feed.queue.append(Z)
    enkf = EnKF(variant={"auto": Variant.AUTO, "senkf": Variant.SENKF, "es": Variant.ES_ENKF}[variant],
                inflation=inflation, dtype=np.float64, center_perturbations=center)
    ref, info = enkf.analysis(E, y, Observation(lambda _: Y, 11, R), feed)
    got, d_used, v_used = core.analysis(E, Y, y, R, Z, variant, inflation, center)
    assert d_used == info.d_used == du
    assert v_used == {Variant.SENKF: 1, Variant.ES_ENKF: 2}[info.variant]
    assert np.abs(ref - E).max() > 1e-3  # the analysis moved the ensemble
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_analysis_all_missing_is_forecast_only(core_for):
    E, Y, y, R, _ = _case(10, 4)
    got, d_used, v_used = core_for(TINY).analysis(E, Y, np.full(11, np.nan), R, np.zeros(0))
    assert (d_used, v_used) == (0, 0) and np.array_equal(got, E)


def _python_with_c_normals(core, model, settings, seed):
    """OnlineEstimator whose generator hands out the C session's Philox normals."""
    est = OnlineEstimator(model, settings)
    M, n = settings.ensemble_size, model.n
    z0 = core.normals(seed, 0, 0, M * n).reshape(M, n)
    est.E = (model.xi_eq + settings.initial_bias) + z0 * np.sqrt(settings.initial_variance)
    est.rng = Feed()
    return est


@pytest.mark.parametrize("folder,variant,model_error,center", [(TINY, "auto", True, False), (TINY, "es", False, True),
                                                              (SHIPPED, "auto", True, False)],
                         ids=["tiny", "tiny-es-centred", "shipped"])
def test_session_equals_online_estimator(core_for, folder, variant, model_error, center):
    core, model = core_for(folder), load_model(folder)
    M, seed = 30, 11
    # the bare filter: the gate, the stuck-sensor detector and the predictive σ are not ported to C yet
    settings = EstimatorSettings(ensemble_size=M, variant=variant, seed=seed, model_error=model_error,
                                 inflation=1.02, center_perturbations=center, innovation_gate=0, stuck_cycles=0,
                                 predictive_error=False)
    py = _python_with_c_normals(core, model, settings, seed)
    c = core.session(ensemble_size=M, variant=variant, seed=seed, model_error=model_error, inflation=1.02,
                     center_perturbations=center)
    np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-14)
    rng = np.random.default_rng(5)
    cp0 = py.summary()["Cp"][0]
    for k in range(1, 6):
        cp = cp0 + 0.02 * rng.standard_normal(11)
        cp[rng.integers(0, 11, size=k - 1)] = np.nan  # sensors drop out
        du = int(np.isfinite(cp).sum())
        py.rng.queue += [core.normals(seed, k, 1, M * model.n).reshape(M, model.n),
                         core.normals(seed, k, 2, M * du).reshape(M, du)]
        py.step(cp)
        c.step(cp)
        s, o = py.summary(), c.outputs()
        assert o["cycle"] == py.k == k and o["n_assimilated"] == py.n_assimilated == du
        for q in ("C_L", "C_D", "alpha", "alpha_dot"):
            np.testing.assert_allclose(o[q], s[q], rtol=1e-9, atol=1e-12)
        for q in ("Cp", "xi"):
            np.testing.assert_allclose(o[q][0], s[q][0], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(o[q][1], s[q][1], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose([o["spread"], o["innovation_rms"]], [s["spread"], py.innovation_rms], rtol=1e-9)
        np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-9 * np.abs(py.E).max())


def _python_rank(model, E, y, R):
    used = np.flatnonzero(~np.isnan(y))
    J = CasadiJacobian.from_torch(model.loads, rows=slice(0, 11))(E)[:, used]
    Jw = whitened_jacobians(J, ensemble_cov_sqrt(E), Covariance(R[used]))
    return effective_rank(spectrum(gramians(Jw)[0])[0], 0.99)


def test_gramian_rank_equals_observability(core_for):
    model, core = load_model(SHIPPED), core_for(SHIPPED)
    rng = np.random.default_rng(2)
    R = np.full(11, 1e-4) + model.cp_model_error
    ranks = []
    for used in (11, 3, 1):
        E = model.xi_eq + 0.05 * rng.standard_normal((50, model.n)) @ rng.standard_normal((model.n, model.n))
        y = np.zeros(11)
        y[used:] = np.nan
        r = core.gramian_rank(E, y, R)
        assert r == _python_rank(model, E, y, R)
        ranks.append(r)
    assert len(set(ranks)) > 1  # the sensors used change it
    assert core.gramian_rank(E, np.full(11, np.nan), R) == 0


@pytest.mark.slow  # 250 cycles at M = 200 in both paths: ≈ 10 s
def test_a_whole_run_stays_equal(core_for):
    """Fed the same normals, the C run stays on the Python run for a case's 250 cycles (2.7e-15 on
    the test case 0020): any difference between the two FMUs is the generator's, not the filter's."""
    core, model = core_for(SHIPPED), load_model(SHIPPED)
    M, seed = 200, 4
    py = _python_with_c_normals(core, model, EstimatorSettings(ensemble_size=M, seed=seed), seed)
    c = core.session(ensemble_size=M, seed=seed)
    cp0 = py.summary()["Cp"][0]
    rng = np.random.default_rng(0)
    for k in range(1, 251):
        y = cp0 + 0.3 * np.sin(0.05 * k + np.arange(11)) + 0.01 * rng.standard_normal(11)
        py.rng.queue += [core.normals(seed, k, 1, M * model.n).reshape(M, model.n),
                         core.normals(seed, k, 2, M * 11).reshape(M, 11)]
        py.step(y)
        c.step(y)
    np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-9 * np.abs(py.E).max())
