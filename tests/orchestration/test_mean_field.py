"""The master's field for an estimator that writes none (the native unit): the caller's decoder
(``figures.mean_field_decoder``) at the unit's ensemble-mean latent state, as the Python unit's
``vorticity_file`` holds it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator_fmu.artifact import load_model
from estimator_fmu.fmu.session import OnlineEstimator
from latentgust_contract.settings import EstimatorSettings
from orchestration.figures import mean_field_decoder
from orchestration.master import _mean_field

TINY = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


class _Unit:
    """The two things the master reads of an estimator FMU here: its variables and real outputs."""

    def __init__(self, xi: np.ndarray, writes_field: bool):
        self.xi = xi
        self.vars = {f"xi_mean[{i + 1}]": None for i in range(16)}
        if writes_field:
            self.vars["vorticity_file"] = None

    def real(self, names):
        return [float(self.xi[int(n[8:-1]) - 1]) if int(n[8:-1]) <= self.xi.size else 0.0 for n in names]


def test_the_field_of_a_unit_without_one_is_the_python_units_field():
    model = load_model(TINY)
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=20, seed=3))
    est.step(np.asarray(model.denormalise("cp", np.zeros(11)), float))
    xi = est.E.mean(axis=0)
    field = _mean_field(_Unit(xi, writes_field=False), mean_field_decoder(TINY))
    np.testing.assert_array_equal(field(), est.vorticity_mean())  # the same ξ̄, the same decoder


def test_a_unit_that_writes_its_field_or_a_run_without_a_model_gets_none():
    xi = np.zeros(4)
    assert _mean_field(_Unit(xi, writes_field=True), mean_field_decoder(TINY)) is None
    assert _mean_field(_Unit(xi, writes_field=False), None) is None
