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
