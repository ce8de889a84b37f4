"""EnKF's optional hooks (issue 28): ``on_forecast(Ef)`` and ``on_analysis(Ea, y)`` see every
cycle's ensembles and change nothing; the estimator's settings route filter options by the
signal table (a new option is a table row plus its use in the filter)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from estimator_fmu import HMM, Dynamics, EnKF, InitialEnsemble, Observation

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


def _hmm():
    F = np.array([[0.9, 0.2], [-0.1, 0.95]])
    return HMM(Dynamics(lambda E, t: E @ F.T, 2, np.diag([0.05, 0.02])),
               Observation(lambda E: E[:, :1], 1, np.array([0.1])), InitialEnsemble(np.zeros(2), np.eye(2)))


def test_hooks_see_every_forecast_and_analysis_and_change_nothing():
    hmm, ys = _hmm(), [np.array([0.3]), np.array([np.nan]), np.array([-0.2])]
    plain = EnKF().assimilate(hmm, ys, 20, np.random.default_rng(5), keep_ensembles=True)
    seen_f, seen_a = [], []
    hooked = EnKF(on_forecast=lambda Ef: seen_f.append(Ef.copy()),
                  on_analysis=lambda Ea, y: seen_a.append((Ea.copy(), y.copy())))
    res = hooked.assimilate(hmm, ys, 20, np.random.default_rng(5), keep_ensembles=True)
    np.testing.assert_array_equal(res.mean, plain.mean)
    assert len(seen_f) == len(seen_a) == len(ys)
    for k, (Ea, y) in enumerate(seen_a, start=1):
        np.testing.assert_array_equal(Ea, res.ensembles[k])
        np.testing.assert_array_equal(y, ys[k - 1])
    np.testing.assert_array_equal(seen_a[1][0], seen_f[1])  # all-NaN y: the analysis is the forecast
    assert not np.array_equal(seen_a[0][0], seen_f[0])


def test_settings_route_the_filter_options_of_the_table():
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import OnlineEstimator
    from latentgust_contract.settings import EstimatorSettings
    from latentgust_contract.signals import ESTIMATOR

    s = EstimatorSettings(ensemble_size=8, inflation=1.05)
    est = OnlineEstimator(load_model(FIXTURE), s)
    routed = {row.filter: getattr(s, row.setting) for row in ESTIMATOR if row.filter}
    assert routed == s.filter_options() and "inflation" in routed
    assert {k: getattr(est.enkf, k) for k in routed} == routed


def test_a_new_option_is_one_table_row():
    """``center_perturbations`` was an EnKF constant; its one row in the signal table makes it a
    setting, a case field, an estimator-FMU parameter and a flag, and reaches the filter."""
    import argparse

    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.latentgust_estimator import LatentGustEstimator
    from estimator_fmu.fmu.session import OnlineEstimator
    from latentgust_contract.case import CosimCase, add_flags, flag_values
    from latentgust_contract.settings import EstimatorSettings
    from latentgust_contract.signals import case_parameters

    est = OnlineEstimator(load_model(FIXTURE), EstimatorSettings(ensemble_size=8, center_perturbations=True))
    assert est.enkf.center_perturbations is True
    assert EstimatorSettings().center_perturbations is False and CosimCase().center_perturbations is False
    assert case_parameters(CosimCase(center_perturbations=True))["center_perturbations"] is True
    assert "center_perturbations" in {v.name for v in LatentGustEstimator(instance_name="t").vars.values()}
    p = argparse.ArgumentParser()
    add_flags(p)
    assert flag_values(p.parse_args(["--center-perturbations"]))["center_perturbations"] is True
