"""The observation-error block of the card and Σ_y = sensor noise + pressure-head model error."""

import copy
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from estimator_fmu.artifact import check_card, load_model
from estimator_fmu.errors import ArtifactSchemaError, ConfigError
from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator, cp_variances
from latentgust_contract.errors import ContractError
from training.train.metrics import observation_error

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture(scope="module")
def model():
    return load_model(FIXTURE)


def test_observation_error_is_the_normalised_mse_per_sensor():
    val = {"cp_rmse": [0.2, 0.5, 1.0], "n_cases": 3}
    norm = {"cp": {"std": [2.0, 0.5, 4.0]}}
    block = observation_error(val, norm)
    np.testing.assert_allclose(block["cp_variance"], [0.01, 1.0, 0.0625], rtol=1e-15)
    assert block["split"] == "validation" and "normalised" in block["units"]
    with pytest.raises(ValueError, match="sensors"):
        observation_error(val, {"cp": {"std": [1.0, 1.0]}})


def test_fixture_card_block_matches_its_validation_metrics(model):
    card = model.card
    expect = (np.asarray(card["metrics"]["validation"]["cp_rmse"])
              / np.asarray(card["normalisation"]["cp"]["std"])) ** 2
    np.testing.assert_allclose(model.cp_model_error, expect, rtol=1e-12)


def test_sigma_y_adds_the_model_error_only_when_asked(model):
    on = cp_variances(model, EstimatorSettings(noise_variance_cp=1e-3))
    off = cp_variances(model, EstimatorSettings(noise_variance_cp=1e-3, model_error=False))
    np.testing.assert_allclose(off, np.full(11, 1e-3), rtol=0)
    np.testing.assert_allclose(on, 1e-3 + model.cp_model_error, rtol=1e-15)
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=8))
    np.testing.assert_allclose(est.hmm.observation.R.variances, 1e-4 + model.cp_model_error, rtol=1e-15)


def test_old_card_without_the_block_needs_model_error_off(model, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(FIXTURE, old)
    card = json.loads((old / "card.json").read_text())
    del card["observation_error"]
    (old / "card.json").write_text(json.dumps(card))
    m = load_model(old)
    assert m.cp_model_error is None
    with pytest.raises(ConfigError, match="observation_error"):
        OnlineEstimator(m, EstimatorSettings(ensemble_size=8))
    est = OnlineEstimator(m, EstimatorSettings(ensemble_size=8, model_error=False))
    np.testing.assert_allclose(est.hmm.observation.R.variances, 1e-4, rtol=0)
    with pytest.raises(ContractError, match="model_error"):
        EstimatorSettings(model_error=1)


@pytest.mark.parametrize("bad", [[0.1] * 10, [0.1] * 10 + [-1.0], [0.1] * 10 + [float("nan")]])
def test_check_card_rejects_a_bad_block(model, bad):
    card = copy.deepcopy(model.card)
    card["observation_error"]["cp_variance"] = bad
    with pytest.raises(ArtifactSchemaError, match="observation_error"):
        check_card(card)
