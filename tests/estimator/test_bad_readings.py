"""Bad readings and divergence in ``OnlineEstimator.step`` (issue 25 §2), on the shipped model.

The truth is a twin: the model's own open-loop forecast from a displaced latent state, read by its
pressure head, plus sensor noise of variance 1e-4 (normalised). Each fault is injected at one
sensor; the faulted run's C_L and α must stay within the clean run's reported σ of it at every
cycle (the same seed: they differ only by the perturbation draws after the fault), and the health
outputs must say what was dropped. A gate switched off lets the 1e300 reading through: the
ensemble then diverges and the step raises the named error (the FMU's fmi2Error).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimator_fmu.errors import NonFiniteEnsembleError
from estimator_fmu.fmu.session import COLLAPSED, OK, EstimatorSettings, OnlineEstimator
from latentgust_contract.card import SHIPPED_MODEL

MODEL = Path(__file__).resolve().parents[2] / SHIPPED_MODEL
K, M, AT, SENSOR = 60, 60, 20, 5


@pytest.fixture(scope="module")
def twin():
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fastpath import DenseStack, latent_dynamics
    from estimator_fmu.networks import LOADS_OUTPUTS

    model = load_model(MODEL)
    dyn = latent_dynamics(model, Q=np.zeros((model.n, model.n)), dtype=np.float64, M_max=1)
    x, xs = model.xi_eq[None] + 0.3, []
    for k in range(K):
        x = dyn.f(x, k * model.forecast.dt)
        xs.append(x[0].copy())
    L = DenseStack(model.loads, np.float64, K)(np.array(xs))
    cp = model.denormalise("cp", L[:, LOADS_OUTPUTS["cp"]])
    sd = 1e-2 * np.asarray(model.card["normalisation"]["cp"]["std"], float)  # √1e-4 in physical Cp
    readings = cp + sd * np.random.default_rng(1).standard_normal(cp.shape)
    return model, readings, sd


def _run(model, readings, **kw):
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=M, seed=3, **kw))
    rows, health = [], []
    for y in readings:
        est.step(y)
        s = est.summary()
        rows.append([s["C_L"][0], s["C_L"][1], s["alpha"][0], s["alpha"][1], s["spread"]])
        health.append((est.n_rejected, est.n_stuck, est.status))
    return np.array(rows), np.array(health), est


def _fault(readings, sd, case):
    y = readings.copy()
    if case in ("1e6", "1e30", "1e300"):
        y[AT, SENSOR] = float(case)
    elif case == "stuck":
        y[AT:, SENSOR] = y[AT, SENSOR]
    elif case == "bias 10σ":
        y[AT:, SENSOR] += 10 * sd[SENSOR]
    return y


@pytest.mark.parametrize("case", ["1e6", "1e30", "1e300", "stuck", "bias 10σ"])
def test_a_bad_reading_leaves_the_estimate_within_its_spread(twin, case):
    model, readings, sd = twin
    clean, h0, _ = _run(model, readings)
    bad, h, est = _run(model, _fault(readings, sd, case))
    assert np.all(np.isfinite(bad)) and np.all(h[:, 2] == OK)
    for mean, std in ((0, 1), (2, 3)):  # C_L, α: within the clean run's σ
        assert np.all(np.abs(bad[:, mean] - clean[:, mean]) <= clean[:, std]), (case, mean)
    assert h0[:, :2].sum() == 0  # the clean run drops nothing
    if case in ("1e6", "1e30", "1e300"):
        assert h[AT, 0] == 1 and h[:, 0].sum() == 1  # that one reading, in that cycle only
    elif case == "stuck":  # the gate or, after stuck_cycles equal readings, the stuck detector
        assert h[AT + 9:, 1].min() == 1 and est.n_stuck == 1


def test_without_the_gate_a_1e300_reading_diverges_with_a_named_error(twin):
    model, readings, sd = twin
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=M, seed=3, innovation_gate=0.0))
    y = _fault(readings, sd, "1e300")
    with pytest.raises(NonFiniteEnsembleError, match=f"cycle {AT + 1}"):
        for row in y:
            est.step(row)


def test_a_saturated_ensemble_is_reported_collapsed(twin):
    model, readings, _ = twin
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=M, seed=3))
    est.step(readings[0])
    assert est.status == OK and not est.messages
    est.E = 1e6 + est.E  # members differ, but every one saturates the decoder: one Cp for all
    est.step(np.full(11, np.nan))
    assert est.status == COLLAPSED and est.collapsed_cycles == 1
    assert any("collapsed" in m for m in est.messages)
