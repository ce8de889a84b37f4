"""The C analysis and session equal the Python EnKF (estimator_fmu/filters.py) and OnlineEstimator
(estimator_fmu/fmu/session.py) to 1e-9 when both are fed the same standard normals (the test hook:
a generator stand-in that hands Python the C's Philox draws), with the Python defaults: the
innovation gate, the stuck-sensor check, the collapse check and the predictive σ, and each
adaptive inflation (EnKF-N, innovation-based); the Gramian rank equals
estimator_fmu.observability's effective rank on the sensors used."""

import numpy as np
import pytest

from estimator_fmu.artifact import load_model
from estimator_fmu.filters import EnKF, Inflation, Variant, gate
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


class CNormals:
    """A numpy Generator stand-in that hands Python the C session's Philox normals: in cycle k
    (set before each step) the first draw is the process noise (purpose 1), the second the
    observation perturbations (purpose 2), of whatever size Python asks for (the readings left
    after the gate and the stuck check; none with EnKF-N)."""

    def __init__(self, core, seed):
        self.core, self.seed, self.k, self.calls = core, seed, 0, 0

    def cycle(self, k):
        self.k, self.calls = k, 0

    def standard_normal(self, shape):
        self.calls += 1
        assert self.calls <= 2, "more than two draws in a cycle"
        return self.core.normals(self.seed, self.k, self.calls, int(np.prod(shape))).reshape(shape)


def _case(M, n, d=11, seed=0):
    rng = np.random.default_rng(seed)
    E = rng.standard_normal((M, n))
    Y = E @ rng.standard_normal((n, d)) + 0.1 * np.tanh(E[:, :1]) + 0.05 * rng.standard_normal((M, d))
    y = Y.mean(0) + 0.3 * rng.standard_normal(d)
    R = 10 ** rng.uniform(-3, -1, d)
    return E, Y, y, R, rng


ADAPTIVE = {"none": Inflation.FIXED, "enkf_n": Inflation.ENKF_N, "innovation": Inflation.INNOVATION,
            "innovation-small": Inflation.INNOVATION}


@pytest.mark.parametrize("variant,M,missing,inflation,center,adaptive", [
    ("senkf", 40, (), 1.0, False, "none"), ("senkf", 40, (2, 7), 1.05, True, "none"),
    ("es", 40, (0,), 1.0, False, "none"), ("es", 40, (), 1.1, True, "none"), ("auto", 8, (3,), 1.0, False, "none"),
    ("auto", 40, (1, 2, 3, 4, 5, 6, 7, 8, 9, 10), 1.0, False, "none"),
    ("senkf", 40, (4,), 1.0, False, "innovation"), ("es", 40, (), 1.02, True, "innovation"),
    ("senkf", 40, (), 1.0, False, "innovation-small"),
    ("auto", 40, (), 1.0, False, "enkf_n"), ("auto", 40, (0, 5), 1.03, False, "enkf_n"),
    ("auto", 8, (), 1.0, False, "enkf_n")])
def test_analysis_equals_python_enkf(core_for, variant, M, missing, inflation, center, adaptive):
    core = core_for(TINY)
    E, Y, y, R, rng = _case(M, 5)
    if adaptive == "innovation":  # innovations larger than the spread predicts: ρ² above its floor of 1
        y = Y.mean(0) + 3 * Y.std(0) * np.sign(y - Y.mean(0))
    if adaptive == "innovation-small":  # smaller than predicted: ρ² pulled below 1, clipped to it
        y = Y.mean(0) + 0.1 * Y.std(0) * np.sign(y - Y.mean(0))
    y[list(missing)] = np.nan
    du = 11 - len(missing)
    Z = rng.standard_normal((M, du))
    enkf = EnKF(variant={"auto": Variant.AUTO, "senkf": Variant.SENKF, "es": Variant.ES_ENKF}[variant],
                inflation=inflation, dtype=np.float64, center_perturbations=center, adaptive=ADAPTIVE[adaptive])
    rho2 = 1.0
    for _ in range(2):  # twice: the innovation-based ρ² is carried from one analysis to the next
        feed = Feed()
        feed.queue.append(Z)
        ref, info = enkf.analysis(E, y, Observation(lambda _: Y, 11, R), feed)
        got, d_used, v_used, l_used, rho2 = core.analysis(E, Y, y, R, Z, variant, inflation, center,
                                                          adaptive.removesuffix("-small"), rho2)
        assert d_used == info.d_used == du
        assert v_used == {Variant.SENKF: 1, Variant.ES_ENKF: 2}[info.variant]
        assert np.abs(ref - E).max() > 1e-3  # the analysis moved the ensemble
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
        np.testing.assert_allclose(l_used, info.inflation, rtol=1e-9)
        if adaptive.startswith("innovation"):
            np.testing.assert_allclose(rho2, enkf.rho2, rtol=1e-12)
    if adaptive == "innovation-small":
        assert l_used == rho2 == 1.0  # the floor held
    elif adaptive != "none":
        assert l_used != 1.0  # the adaptive inflation acted


def test_analysis_all_missing_is_forecast_only(core_for):
    E, Y, y, R, _ = _case(10, 4)
    got, d_used, v_used, l_used, _ = core_for(TINY).analysis(E, Y, np.full(11, np.nan), R, np.zeros(0))
    assert (d_used, v_used, l_used) == (0, 0, 1.0) and np.array_equal(got, E)


def test_gate_equals_python_gate(core_for):
    E, Y, y, R, _ = _case(30, 4)
    y[[1, 8]] = y[[1, 8]] + 40 * np.sqrt(Y[:, [1, 8]].var(0, ddof=1) + R[[1, 8]])  # two outliers at ≈ 40σ
    y[3] = np.nan
    y[5] = 1e300  # far out, but its ratio is finite: rejected by a threshold only
    Y[:, 6], y[6] = -1e308, 1e308  # the ensemble mean overflows: a non-finite ratio, rejected even without a gate
    for threshold in (0.0, 3.0, 30.0, 100.0):
        want = gate(Y, y, R, threshold)
        np.testing.assert_array_equal(core_for(TINY).gate(Y, y, R, threshold), want)
    assert list(np.flatnonzero(gate(Y, y, R, 0.0))) == [6]
    assert list(np.flatnonzero(gate(Y, y, R, 30.0))) == [1, 5, 6, 8]


def _python_with_c_normals(core, model, settings, seed):
    """OnlineEstimator whose generator hands out the C session's Philox normals (:class:`CNormals`)."""
    est = OnlineEstimator(model, settings)
    M, n = settings.ensemble_size, model.n
    z0 = core.normals(seed, 0, 0, M * n).reshape(M, n)
    est.E = (model.xi_eq + settings.initial_bias) + z0 * np.sqrt(settings.initial_variance)
    est.rng = CNormals(core, seed)
    return est


def _readings(cp0, K, rng):
    """K cycles of readings: noise, sensors that drop out, an outlier the gate rejects (cycle 3,
    sensor 4: 1e6), a sensor stuck from cycle 2 on (sensor 9: the same value, caught at cycle 11)."""
    rows = []
    for k in range(1, K + 1):
        cp = cp0 + 0.02 * rng.standard_normal(11)
        cp[rng.integers(0, 11, size=(k - 1) % 4)] = np.nan  # sensors drop out
        if k == 3:
            cp[4] = 1e6
        if k >= 2:
            cp[9] = cp0[9] + 0.013
        rows.append(cp)
    return rows


HEALTH = ("n_assimilated", "n_rejected", "rejected_total", "ensemble_status")


def _python_health(py):
    return {"n_assimilated": py.n_assimilated, "n_rejected": py.n_rejected + py.n_stuck,
            "rejected_total": py.rejected_total, "ensemble_status": py.status}


@pytest.mark.parametrize("folder,kw", [
    (TINY, {}), (TINY, {"variant": "es", "model_error": False, "center_perturbations": True}),
    (TINY, {"adaptive_inflation": "innovation", "model_error": False, "noise_variance_cp": 1e-6}),
    (TINY, {"adaptive_inflation": "enkf_n"}),
    (TINY, {"collapse_fraction": 0.5}),
    (TINY, {"collapse_fraction": 0.5, "noise_variance_cp": 1e-5, "model_error": False}),  # the latent floor
    (TINY, {"predictive_error": False, "innovation_gate": 0.0}),
    (SHIPPED, {}), (SHIPPED, {"adaptive_inflation": "enkf_n", "process_noise_variance": 1e-3}), ("pod", {})],
    ids=["tiny", "tiny-es-centred", "tiny-innovation", "tiny-enkf-n", "tiny-collapse", "tiny-latent-collapse",
         "tiny-no-sigma-no-gate", "shipped", "shipped-enkf-n", "pod"])
def test_session_equals_online_estimator(core_for, folder, kw, request):
    """At the Python defaults (gate 100, stuck after 10 cycles, predictive σ) and variations, and on a
    POD-family artifact (``conftest.write_pod_model``): every output and health count equal after
    each of 13 cycles."""
    folder = request.getfixturevalue("pod_model") if folder == "pod" else folder
    core, model = core_for(folder), load_model(folder)
    M, seed, K = 30, 11, 13
    settings = EstimatorSettings(ensemble_size=M, seed=seed, inflation=1.02,
                                 **{k: (None if k == "process_noise_variance" and not v else v) for k, v in kw.items()})
    py = _python_with_c_normals(core, model, settings, seed)
    c = core.session(ensemble_size=M, seed=seed, inflation=1.02, **kw)
    np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-14)
    rng = np.random.default_rng(5)
    seen = {"rejected": 0, "stuck": 0, "collapsed": 0, "inflation": 1.0}
    for k, cp in enumerate(_readings(py.summary()["Cp"][0], K, rng), start=1):
        py.rng.cycle(k)
        py.step(cp)
        c.step(cp)
        s, o = py.summary(), c.outputs()
        assert o["cycle"] == py.k == k
        assert {h: o[h] for h in HEALTH} == _python_health(py), k
        for q in ("C_L", "C_D", "alpha", "alpha_dot"):
            np.testing.assert_allclose(o[q], s[q], rtol=1e-9, atol=1e-12)
        for q in ("Cp", "xi"):
            np.testing.assert_allclose(o[q][0], s[q][0], rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(o[q][1], s[q][1], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose([o["spread"], o["innovation_rms"], o["prior_inflation"]],
                                   [s["spread"], py.innovation_rms, py.prior_inflation], rtol=1e-9)
        np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-9 * np.abs(py.E).max())
        assert c.messages == py.messages  # the same warnings, word for word
        seen["rejected"] += py.n_rejected
        seen["stuck"] += py.n_stuck
        seen["collapsed"] += py.status
        seen["inflation"] = max(seen["inflation"], py.prior_inflation)
    gate_on = settings.innovation_gate > 0
    assert seen["rejected"] >= gate_on and seen["stuck"] == K - 10  # the outlier and the stuck sensor were caught
    # collapsed: with a high floor, or without the gate (the 1e6 reading assimilated: issue 25's frozen estimate)
    assert (seen["collapsed"] > 0) == (settings.collapse_fraction > 0.1 or not gate_on)
    if settings.adaptive_inflation != "none":
        assert seen["inflation"] > 1.0, seen  # the adaptive inflation acted
    if settings.predictive_error and model.loads_model_error is not None:  # σ holds the card's loads_variance
        s = py.summary()
        assert s["C_L"][1] ** 2 > model.loads_model_error["C_L"]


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
        py.rng.cycle(k)
        py.step(y)
        c.step(y)
    np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-9 * np.abs(py.E).max())
    np.testing.assert_allclose(c.outputs()["C_L"], py.summary()["C_L"], rtol=1e-9)


@pytest.mark.parametrize("ratio", [4.0, 0.0])
def test_recovery_equals_online_estimator(core_for, ratio):
    """The recovery from the training catalogue (estimator_fmu.recovery) in both units: the ensemble
    placed at a catalogue state at α ≈ 30° while the readings are the steady α = 0 flow's (sensor 3
    out), Σ_y the noise alone; the move at cycle 30 (the third failed check), the same warning word for word and
    every output equal after each cycle; with the ratio 0 neither moves."""
    core, model = core_for(SHIPPED), load_model(SHIPPED)
    M, seed = 30, 3
    kw = dict(ensemble_size=M, seed=seed, model_error=False, recovery_ratio=ratio)
    py = _python_with_c_normals(core, model, EstimatorSettings(**kw), seed)
    c = core.session(**kw)
    cp0 = py.summary()["Cp"][0]
    E = py.E - py.E.mean(axis=0) + model.catalogue[124]
    py.E, c.E = E.copy(), E.copy()
    rng = np.random.default_rng(0)
    moves = []
    for k in range(1, 41):
        y = cp0 + 0.01 * rng.standard_normal(11)
        y[2] = np.nan  # a sensor out: the misfits average over the sensors read
        py.rng.cycle(k)
        py.step(y)
        c.step(y)
        assert c.messages == py.messages
        assert c.outputs()["recoveries"] == py.recoveries
        np.testing.assert_allclose(c.E, py.E, rtol=0, atol=1e-9 * np.abs(py.E).max())
        for q in ("C_L", "alpha"):
            np.testing.assert_allclose(c.outputs()[q], py.summary()[q], rtol=1e-9, atol=1e-12)
        moves += [k] * bool(py.messages)
    assert moves == ([30] if ratio else [])
