"""The loads head's representation error (training.train.calibration), its place in the card, the
predictive σ the estimator reports with it, and the calibration scores (orchestration.scores)."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from estimator_fmu.artifact import load_model
from estimator_fmu.errors import ArtifactSchemaError
from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
from estimator_fmu.networks import LOADS_OUTPUTS
from orchestration.scores import finish, gust_window, sums
from training.train.calibration import add_to_card, case_errors, loads_block

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture()
def card_copy(tmp_path):
    shutil.copytree(FIXTURE, tmp_path / "m")
    return tmp_path / "m"


def test_case_errors_are_the_head_at_the_encoded_truth_minus_the_truth():
    model = load_model(FIXTURE)
    ny, nx = model.field_shape
    rng = np.random.default_rng(0)
    w = rng.standard_normal((3, ny, nx)).astype(np.float32)
    truth = {"C_L": rng.standard_normal(3), "C_D": rng.standard_normal(3), "alpha": 0.1 * rng.random(3),
             "alpha_dot": 0.1 * rng.standard_normal(3)}
    err = case_errors(model, w, truth)
    kin = None
    if model.card["architecture"]["kinematics"]:
        kin = torch.as_tensor(np.stack([model.normalise("alpha", truth["alpha"]),
                                        model.normalise("alpha_dot", truth["alpha_dot"])], 1), dtype=torch.float32)
    with torch.no_grad():
        L = model.loads(model.encoder(torch.as_tensor(model.normalise("vorticity", w))[:, None], kin)).double().numpy()
    cl = model.denormalise("cl", L[:, LOADS_OUTPUTS["CL"]][:, 0])
    np.testing.assert_allclose(err["C_L"], cl - truth["C_L"], rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="one per snapshot"):
        case_errors(model, w, dict(truth, C_L=truth["C_L"][:2]))


def test_the_card_block_round_trips_and_widens_the_reported_sigma(card_copy):
    before = json.loads((card_copy / "card.json").read_text())
    r = {"C_L": 0.04, "C_D": 0.01, "alpha": 1e-4, "alpha_dot": 4e-3}
    card = add_to_card(card_copy, loads_block(r, 15))
    assert list(card) == list(before)  # the card's own key order kept
    model = load_model(card_copy)
    assert model.loads_model_error == r
    on = OnlineEstimator(model, EstimatorSettings(ensemble_size=20, seed=1))
    off = OnlineEstimator(model, EstimatorSettings(ensemble_size=20, seed=1, predictive_error=False))
    for est in (on, off):
        est.step(np.full(11, np.nan))
    for q in r:
        m_on, s_on = on.summary()[q]
        m_off, s_off = off.summary()[q]
        assert m_on == m_off and math.isclose(s_on**2, s_off**2 + r[q], rel_tol=1e-12)


def test_a_bad_loads_variance_is_a_schema_error(card_copy):
    add_to_card(card_copy, {"loads_variance": {"C_L": -1.0, "C_D": 0.0, "alpha": 0.0, "alpha_dot": 0.0}})
    with pytest.raises(ArtifactSchemaError, match="loads_variance"):
        load_model(card_copy)


def test_scores_of_a_calibrated_gaussian():
    rng = np.random.default_rng(2)
    n = 200_000
    s = rng.uniform(0.5, 2.0, n)
    x = s * rng.standard_normal(n)
    f = finish(sums(np.zeros(n), s, x))
    assert abs(f["coverage_1sigma"] - 0.6827) < 0.005 and abs(f["coverage_2sigma"] - 0.9545) < 0.003
    assert abs(f["spread_skill"] - 1.0) < 0.01
    assert np.allclose(f["pit"], 0.1, atol=0.005)
    # CRPS of N(0, σ²) at its own draws: σ/√π on average
    assert abs(f["crps"] - np.mean(s) / math.sqrt(math.pi)) < 0.01
    g = finish(sums(np.zeros(n), 0.5 * s, x))  # overconfident: a U-shaped PIT, spread/skill 0.5
    assert abs(g["spread_skill"] - 0.5) < 0.01 and g["pit"][0] > 0.15 and g["pit"][-1] > 0.15


def test_gust_window_starts_when_the_gust_reaches_the_leading_edge():
    t = np.arange(0, 3, 0.024)
    w = gust_window(t, t0=0.5)
    assert math.isclose(t[w][0], 1.3, abs_tol=0.024) and math.isclose(t[w][-1], 1.8, abs_tol=0.024)


def test_filter_residual_is_the_error_variance_the_spread_does_not_hold():
    from training.train.calibration import filter_residual

    seed = {q: {"rmse": 2.0, "spread_skill": 0.5} for q in ("C_L", "C_D", "alpha", "alpha_dot")}
    run = {"per_seed": [seed, dict(seed, C_L={"rmse": 1.0, "spread_skill": 1.5})], "cases": ["a", "b"], "seeds": [0, 1],
           "settings": {"predictive_error": False}}
    block = filter_residual(run)
    assert block["loads_variance"]["C_D"] == pytest.approx(4.0 * 0.75)
    assert block["loads_variance"]["C_L"] == pytest.approx((3.0 + 0.0) / 2)  # an over-spread seed adds 0
    with pytest.raises(ValueError, match="predictive_error"):
        filter_residual(dict(run, settings={}))


def test_the_isotropic_process_noise_keeps_the_trace_and_the_estimate():
    from training.train.calibration import isotropic_process_noise

    rng = np.random.default_rng(0)
    A = rng.standard_normal((5, 5))
    est = (A @ A.T * 1e-4).tolist()
    block = isotropic_process_noise({"Q": est, "source": "residuals"})
    Q = np.asarray(block["Q"])
    np.testing.assert_allclose(Q, np.trace(np.asarray(est)) / 5 * np.eye(5), rtol=1e-14)
    assert block["Q_estimated"] == est and block["source"] == "residuals" and "trace" in block["Q_rule"]
    assert isotropic_process_noise(block) == block  # idempotent: starts from Q_estimated
    with pytest.raises(ValueError, match="square"):
        isotropic_process_noise({"Q": [[1.0, 2.0]]})


def test_an_isotropic_card_q_is_what_the_estimator_uses(tmp_path):
    """The filter reads the card's Q: after the rewrite its forecast noise is the isotropic one."""
    from training.train.calibration import main

    d = Path(shutil.copytree(FIXTURE, tmp_path / "m"))
    assert main(["--model", str(d), "--isotropic-q", "--write"]) == 0
    card = json.loads((d / "card.json").read_text())
    Q = np.asarray(card["process_noise"]["Q"])
    assert np.count_nonzero(Q - np.diag(np.diag(Q))) == 0 and np.ptp(np.diag(Q)) == 0
    est = OnlineEstimator(load_model(d), EstimatorSettings(ensemble_size=10))
    np.testing.assert_allclose(np.asarray(est.hmm.dynamics.Q.matrix), Q, rtol=1e-14)
