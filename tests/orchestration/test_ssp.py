"""The loop as one SSP 1.0 file (orchestration/ssp.py): the archive validates against the SSP
schema (fmpy's reader), carries units, connections and a Real/Integer/Boolean parameter set, and
runs in fmpy.ssp and in libcosim; both step every unit before passing values, and they equal the
fmpy master's ``order="jacobi-chain"`` to 1e−12 (fmpy.ssp's zero first inputs; libcosim with its
first inputs held at zero, and libcosim's own start — initial outputs — against the chain master
started the same way)."""

import json
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from orchestration.master import CP, CosimCase, run

_CARD = json.loads((Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json").read_text())
H = _CARD["forecast"]["dt"]
STEPS = 4
#: Fig. 5's gust and ramp on the fixture's grid, noisy sensors with dropout and bias, a small ensemble
CASE = CosimCase(t_final=STEPS * H, ensemble_size=30, dropout=0.2, sensor_bias=0.01, noise_variance=1e-3)


@pytest.fixture(scope="module")
def buffer_estimator(model_path, tmp_path_factory) -> Path:
    """The estimator bundling the fixture model with the far-wake buffer in its card (the solver FMU's
    String default, which an SSP cannot change; the fixture was made with the wake dropped)."""
    import shutil

    from orchestration.fmubuild.build import ESTIMATOR, build_fmu
    from solver_fmu.config import wake_fields

    d = tmp_path_factory.mktemp("buffer-model")
    shutil.copytree(model_path, d / "model")
    card = json.loads((d / "model" / "card.json").read_text())
    card["grid"]["wake"] = wake_fields("buffer")
    (d / "model" / "card.json").write_text(json.dumps(card))
    return build_fmu(ESTIMATOR, d, d / "model")


@pytest.fixture(scope="module")
def ssp(fmus, buffer_estimator, tmp_path_factory):
    from orchestration.ssp import build_ssp

    units = {"solver": fmus["solver"], "sensor": fmus["sensor"], "estimator": buffer_estimator}
    return build_ssp(tmp_path_factory.mktemp("ssp") / "LatentGust.ssp", units, CASE), units


def test_the_archive_holds_the_loop_with_units_and_a_typed_parameter_set(ssp):
    from fmpy.ssp.ssd import find_components, get_connections, read_ssd

    path, _ = ssp
    ssd = read_ssd(str(path))  # validates against SystemStructureDescription.xsd
    comps = {c.name: c for c in find_components(ssd.system)}
    assert list(comps) == ["solver", "sensor", "estimator"]
    pairs = {(a.parent.name, a.name, b.parent.name, b.name) for a, b in get_connections(ssd.system)}
    assert {("solver", c, "sensor", f"Cp_true[{i}]") for i, c in enumerate(CP, 1)} <= pairs
    assert {("sensor", c, "estimator", c) for c in CP} <= pairs and len(pairs) == 22
    assert {u.name for u in ssd.units} >= {"1", "rad"}
    types = {(c, p.type) for c, comp in comps.items() for b in comp.parameterBindings
             for ps in b.parameterValues for p in ps.parameters}
    assert {t for _, t in types} == {"Real", "Integer", "Boolean"}
    with zipfile.ZipFile(path) as z:
        assert {"resources/LatentGustSolver.fmu", "resources/LatentGustSensor.fmu",
                "resources/LatentGustEstimator.fmu"} <= set(z.namelist())


@pytest.mark.parametrize("change,match", [({"model_error": False}, "model_error = false"),
                                          ({"start": "rest"}, "solver.start = 'rest'")])
def test_what_fmpy_ssp_cannot_set_is_refused(ssp, change, match):
    """fmpy.ssp reads every Boolean parameter as true and sets no String: a case that needs a false
    Boolean against a true start, or a String other than the FMU's start, is an SSPError."""
    from orchestration.ssp import SSPError, card_of, parameter_set

    _, units = ssp
    card, h = card_of(units["estimator"])
    parameter_set(CASE, card, h, units)  # the case itself can be written
    with pytest.raises(SSPError, match=match):
        parameter_set(replace(CASE, **change), card, h, units)


def test_a_card_whose_wake_is_not_the_solver_default_is_refused(fmus, bundled_estimator):
    """The fixture's card (wake dropped) needs the solver's String ``wake`` changed: no SSP."""
    from orchestration.ssp import SSPError, card_of, parameter_set

    card, h = card_of(bundled_estimator)
    with pytest.raises(SSPError, match="solver.wake = 'drop'"):
        parameter_set(CASE, card, h, {**fmus, "estimator": bundled_estimator})


def _chain(units, start: str) -> dict[str, np.ndarray]:
    res = run(units["solver"], units["estimator"], replace(CASE, order="jacobi-chain"), sensor_fmu=units["sensor"],
              chain_start=start)
    return {"solver.C_L": res.truth["C_L"][1:], "sensor.Cp[1]": res.readings[1:, 0],
            "estimator.C_L_mean": res.estimate["C_L_mean"][1:], "estimator.alpha_std": res.estimate["alpha_std"][1:],
            **{f"solver.{c}": res.truth["Cp"][1:, i] for i, c in enumerate(CP)}}


def _same(a: dict, b: dict, keys) -> None:
    for k in keys:
        x, y = np.asarray(a[k], float), np.asarray(b[k], float)
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=k)
        np.testing.assert_allclose(x[~np.isnan(x)], y[~np.isnan(y)], rtol=0, atol=1e-12, err_msg=k)


@pytest.mark.slow  # three runs of the loop, each unpacking the FMUs afresh (numba compiles the solver's kernels)
def test_fmpy_ssp_libcosim_and_the_chain_master_agree(ssp):
    from orchestration.ssp import simulate_fmpy, simulate_libcosim

    path, units = ssp
    keys = ["solver.C_L", "sensor.Cp[1]", "estimator.C_L_mean", "estimator.alpha_std"]
    fm = simulate_fmpy(path, H, STEPS)
    lc = simulate_libcosim(path, H, STEPS, first="zeros")
    chain = _chain(units, "zeros")
    _same(fm, lc, keys)
    _same(fm, chain, keys)
    lc_own = simulate_libcosim(path, H, STEPS, first="initial")
    _same(lc_own, _chain(units, "initial"), keys)
    assert np.abs(lc_own["estimator.C_L_mean"] - fm["estimator.C_L_mean"]).max() > 1e-6  # the starts differ
    gs = run(units["solver"], units["estimator"], CASE, sensor_fmu=units["sensor"])
    assert np.abs(gs.estimate["C_L_mean"][1:] - fm["estimator.C_L_mean"]).max() > 1e-6  # the lag is visible
