"""The replay plant: a stored solver result replayed through the estimator FMU equals the live
co-simulation of the same case through the solver FMU (same seeds) to round-off; mismatching
recordings stop with a named error before any work; the CLI writes what `cosim` writes."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from orchestration.errors import ModelCardMismatchError
from orchestration.master import CosimCase, run
from orchestration.replay import ReplayMismatchError, ReplaySource, check_source, read_card_summary, replay

STEPS = 4
_CARD = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json"
H = json.loads(_CARD.read_text())["forecast"]["dt"]


def _case(**kw):
    base = dict(t_final=STEPS * H, start="rest", substeps=4, ensemble_size=30, field_every=2, sensor_noise=True,
                sensor_seed=3, filter_seed=5)
    return CosimCase(**{**base, **kw})


@pytest.fixture(scope="module")
def stored(tmp_path_factory, model_path):
    """The same case run by the solver library (the solver FMU's grid and step) and stored."""
    from solver_fmu.cases import paper_gust, paper_ramp
    from solver_fmu.config import SolverConfig, parse_wake, wake_parameter
    from solver_fmu.io import save_result
    from solver_fmu.run import simulate

    c, g = _case(), json.loads(_CARD.read_text())["grid"]
    cfg = SolverConfig(reynolds=g["reynolds"], dx=g["dx"], domain=tuple(g["domain"]), crop=tuple(g["crop"]),
                       wake=parse_wake(wake_parameter(g.get("wake"))), motion=paper_ramp(c.K),
                       gust=paper_gust(c.Dy, c.sigma, c.y0, c.t0), start="rest",
                       t_final=STEPS * H, dt=H / 4, store_interval=H)
    return save_result(simulate(cfg), tmp_path_factory.mktemp("rec") / "case.nc")


@pytest.fixture(scope="module")
def live(fmus, model_path):
    # the replay reads the Cp through the Python sensor model (a plant object bypasses the sensor FMU)
    return run(fmus["solver"], fmus["estimator"], _case(), model_path=model_path, sensor_fmu="python")


def _library(model_path, readings, case):
    """The estimator library (no FMI) driven by the given readings: C_L mean per cycle."""
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator

    est = OnlineEstimator(load_model(model_path), EstimatorSettings(ensemble_size=case.ensemble_size,
                                                                    seed=case.filter_seed))
    out = []
    for y in readings:
        est.step(y)
        out.append(est.summary()["C_L"][0])
    return np.array(out)


def test_replay_of_a_stored_result_equals_the_live_cosimulation(stored, live, fmus, model_path):
    """The file stores the truth in float32 (the result schema): the replayed truth is the live
    truth rounded to float32, exactly; the sensor noise is the same draw; the estimates are what
    the filter gives for those readings (the library, to 1e-12) and differ from the live run's
    only by the rounding of the inputs."""
    src = ReplaySource.from_file(stored)
    res = replay(src, fmus["estimator"], model_path, case=dataclasses.replace(_case(), name=src.name))
    np.testing.assert_allclose(res.t, live.t, rtol=0, atol=1e-12)
    for q in ("C_L", "C_D", "alpha", "alpha_dot", "Cp"):
        np.testing.assert_array_equal(res.truth[q], live.truth[q].astype(np.float32), err_msg=q)
    np.testing.assert_allclose(res.readings[1:] - res.truth["Cp"][1:], live.readings[1:] - live.truth["Cp"][1:],
                               rtol=0, atol=1e-14)
    assert np.abs(res.readings[1:] - res.truth["Cp"][1:]).max() > 1e-4  # the sensor noise is on
    np.testing.assert_allclose(res.estimate["C_L_mean"][1:], _library(model_path, res.readings[1:], _case()),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.estimate["C_L_mean"], live.estimate["C_L_mean"], rtol=1e-5, atol=0)
    np.testing.assert_allclose(res.fields_t, live.fields_t)
    np.testing.assert_array_equal(res.true_fields, live.true_fields)


def test_replay_of_a_cosimulation_truth_equals_it(live, fmus, model_path):
    src = ReplaySource.from_cosim(live)
    res = replay(src, fmus["estimator"], model_path, case=live.case)
    np.testing.assert_allclose(res.estimate["C_L_mean"], live.estimate["C_L_mean"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.true_fields, live.true_fields)


def test_mismatching_recording_is_refused_before_any_work(stored, fmus, model_path):
    src = ReplaySource.from_file(stored)
    view = read_card_summary(model_path)
    bad = dataclasses.replace(src, t=src.t * 1.01, sensor_fraction=src.sensor_fraction[::-1].copy(),
                              crop_shape=(src.crop_shape[0] + 1, src.crop_shape[1]))
    with pytest.raises(ReplayMismatchError) as err:
        check_source(bad, view)
    text = str(err.value)
    assert "Δt" in text and "sensor_fraction" in text and "crop shape" in text
    assert isinstance(err.value, ModelCardMismatchError)
    with pytest.raises(ReplayMismatchError, match="length"):
        replay(src, fmus["estimator"], model_path, t_final=(STEPS + 3) * H)
    check_source(src, view)  # the unchanged recording passes
    assert src.wake is None  # the fixture's rule (dropped), read from the recording's config
    with pytest.raises(ReplayMismatchError, match="wake: recording"):  # made with another wake rule
        check_source(dataclasses.replace(src, wake={"buffer": 0.5}), view)
    check_source(dataclasses.replace(src, wake="unrecorded"), view)  # measurements do not say: not checked


def test_replay_cli_writes_the_cosim_outputs(stored, fmus, model_path, tmp_path, capsys):
    from orchestration.cli import main

    out = tmp_path / "r"
    rc = main(["replay", str(stored), "--model", str(model_path), "--fmus", str(Path(fmus["estimator"]).parent),
               "--ensemble", "20", "--field-every", "2", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    for suffix in (".mcap", ".png", ".nc"):
        assert out.with_suffix(suffix).stat().st_size > 0
    rc = main(["replay", str(tmp_path / "missing.nc"), "--model", str(model_path),
               "--fmus", str(Path(fmus["estimator"]).parent)])
    assert rc == 2 and "cannot replay" in capsys.readouterr().err
