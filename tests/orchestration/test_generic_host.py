"""The Python units as a generic FMI host sees them: a DefaultExperiment and a fixed step declared,
``fmpy simulate`` with its defaults (stop times 0.5 — not a multiple of the step — and 30, where fmpy
doubles the step while (stop − start)/step > 1000), inputs that start missing, the estimator's
communication point checked."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from orchestration.errors import FMUCallError
from orchestration.fmi import FMU
from orchestration.master import CP

_CARD = json.loads((Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json").read_text())
H = _CARD["forecast"]["dt"]


@pytest.mark.parametrize("which", ["solver", "estimator", "bundled"])
def test_a_default_experiment_and_a_fixed_step_are_declared(fmus, bundled_estimator, which):
    md = read_model_description(str(bundled_estimator if which == "bundled" else fmus[which]))
    assert md.coSimulation.canHandleVariableCommunicationStepSize is False
    step = float(md.defaultExperiment.stepSize)
    # the solver's communication_step default; the estimator: its bundled model's Δt, else the shipped models' 0.024
    assert step == (H if which == "bundled" else 0.024)
    assert float(md.defaultExperiment.startTime) == 0.0 and float(md.defaultExperiment.stopTime) > 0


def test_the_estimator_inputs_start_missing(fmus, model_path):
    md = read_model_description(str(fmus["estimator"]))
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "input"}
    assert all(math.isnan(float(starts[c])) for c in CP)
    with FMU(fmus["estimator"], "e") as e:
        e.initialize({"model_path": str(model_path), "ensemble_size": 20})
        e.do_step(0.0, H)  # nothing connected: nothing assimilated
        assert e.integer(["n_assimilated"]) == [0]


def test_the_estimator_checks_the_communication_point(fmus, model_path):
    with FMU(fmus["estimator"], "e") as e:
        e.initialize({"model_path": str(model_path), "ensemble_size": 20})
        for t in (5.0, -3.0):
            with pytest.raises(FMUCallError) as info:
                e.do_step(t, H)
            assert any(f"fmi2DoStep at t = {t!r}, but the estimator is at t = 0.0" in m for m in info.value.messages)
        e.do_step(0.0, H)
        e.do_step(H, H)
        assert e.integer(["cycle"]) == [2]


def test_a_step_of_several_model_steps_is_that_many_cycles(fmus, model_path):
    """h = 2Δt: two cycles, the inputs assimilated in the second (the reading at the step's end)."""
    cp = dict(zip(CP, np.linspace(-1.0, 0.5, 11), strict=True))
    par = {"model_path": str(model_path), "ensemble_size": 20}
    with FMU(fmus["estimator"], "a") as a, FMU(fmus["estimator"], "b") as b:
        a.initialize(par)
        b.initialize(par)
        a.do_step(0.0, 2 * H)  # inputs still NaN: the first cycle is a forecast only
        b.do_step(0.0, H)
        b.set(cp)
        a.set(cp)
        a.do_step(2 * H, 2 * H)
        b.set(dict.fromkeys(CP, math.nan))
        b.do_step(H, H)
        b.set(cp)
        b.do_step(2 * H, H)
        b.do_step(3 * H, H)
        assert a.integer(["cycle"]) == b.integer(["cycle"]) == [4]
        with pytest.raises(FMUCallError):
            a.do_step(4 * H, 1.5 * H)


def _simulate(path, stop, **kw):
    res = simulate_fmu(str(path), stop_time=stop, **kw)
    assert len(res) > 1, "fmpy wrote no results"
    return res


@pytest.mark.parametrize("stop", [0.5, 30.0])
def test_the_bundled_estimator_under_fmpy_simulate_defaults(bundled_estimator, stop):
    res = _simulate(bundled_estimator, stop, start_values={"ensemble_size": 20})
    step = H if stop == 0.5 else 2 * H  # fmpy: 30 / Δt > 1000 → the step doubled
    assert res["time"][-1] == pytest.approx(step * math.floor(stop / step + 1e-9), rel=1e-9)
    assert np.isfinite(res["C_L_mean"]).all()


@pytest.mark.parametrize("stop", [0.5, pytest.param(30.0, marks=pytest.mark.slow)])
def test_the_solver_under_fmpy_simulate_defaults_from_rest(fmus, grid_params, stop):
    """Defaults but the fixture's grid from rest (the default, steady start computes a 20-unit precursor
    on the paper grid first)."""
    start = {k: v for k, v in grid_params.items() if k not in ("communication_step", "substeps")}
    res = _simulate(fmus["solver"], stop, start_values={**start, "start": "rest"}, output=["C_L", "alpha"])
    step = 0.024 if stop == 0.5 else 0.048
    assert res["time"][-1] == pytest.approx(step * math.floor(stop / step + 1e-9), rel=1e-9)
    assert np.isfinite(res["C_L"]).all()


#: the fixed-α model's Δt (models/latentgust-fixed-alpha-*: 0.02), another than the shipped models' 0.024
OTHER_DT = 0.02


@pytest.fixture(scope="module")
def other_dt_model(model_path, tmp_path_factory) -> Path:
    """The fixture model with its forecast step set to 0.02 (the weights do not know Δt)."""
    import shutil

    d = Path(shutil.copytree(model_path, tmp_path_factory.mktemp("dt002") / "model-dt002"))
    card = json.loads((d / "card.json").read_text())
    card["forecast"]["dt"] = OTHER_DT
    (d / "card.json").write_text(json.dumps(card))
    return d


@pytest.mark.parametrize("which", ["estimator", "bundled"])
def test_an_estimator_pointed_at_a_model_with_another_dt_takes_that_step_only(fmus, bundled_estimator,
                                                                             other_dt_model, which):
    """Its DefaultExperiment says 0.024 (the shipped models' Δt, or the bundled model's): a host that
    keeps it gets a named error saying which step to set; the model's 0.02 and its multiples run."""
    fmu = bundled_estimator if which == "bundled" else fmus["estimator"]
    declared = float(read_model_description(str(fmu)).defaultExperiment.stepSize)
    assert declared == pytest.approx(0.024, rel=1e-12)
    with FMU(fmu, "e") as e:
        e.initialize({"model_path": str(other_dt_model), "ensemble_size": 20})
        assert e.real(["model_dt"]) == [OTHER_DT]
        with pytest.raises(FMUCallError) as info:
            e.do_step(0.0, declared)
        text = " ".join(info.value.messages)
        assert f"communication step {declared!r} differs from the model's forecast step model_dt = 0.02" in text
        assert "set the host's communication step to model_dt = 0.02" in text, text
        assert "DefaultExperiment" in text, text
        e.do_step(0.0, OTHER_DT)  # the refusal left the instance usable
        e.do_step(OTHER_DT, 2 * OTHER_DT)
        assert e.integer(["cycle"]) == [3]


def test_an_estimator_bundling_a_model_with_another_dt_declares_it(other_dt_model, tmp_path):
    """Built with the 0.02 model inside: its DefaultExperiment step is 0.02 and fmpy simulate with the
    defaults runs on it (stop 0.5: 25 cycles)."""
    from orchestration.fmubuild.build import ESTIMATOR, build_fmu

    fmu = build_fmu(ESTIMATOR, tmp_path, other_dt_model)
    assert float(read_model_description(str(fmu)).defaultExperiment.stepSize) == OTHER_DT
    res = _simulate(fmu, 0.5, start_values={"ensemble_size": 20}, output=["cycle", "C_L_mean"])
    assert res["time"][-1] == pytest.approx(0.5, rel=1e-9) and res["cycle"][-1] == 25
    assert np.isfinite(res["C_L_mean"]).all()
