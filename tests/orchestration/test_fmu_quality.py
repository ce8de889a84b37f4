"""FMU quality: validation, units and descriptions, FMI status and message of wrong-state
calls, bad parameters, a missing model, NaN/missing/inf sensors; reset, re-instantiation and
independent instances."""

import json
import math
import os
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.validation import validate_fmu

from orchestration.errors import FMUCallError
from orchestration.fmi import FMU
from orchestration.master import CP, EST

ERROR = 3
#: the fixture model's forecast step = the communication step
_CARD = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json"
H = json.loads(_CARD.read_text())["forecast"]["dt"]


def _fails(fn, *args, match: str):
    with pytest.raises(FMUCallError) as info:
        fn(*args)
    assert info.value.status == ERROR, info.value
    assert any(match in m for m in info.value.messages), info.value.messages
    return info.value


@pytest.mark.parametrize("which", ["solver", "estimator"])
def test_validates_with_units_and_descriptions(fmus, which):
    assert validate_fmu(str(fmus[which])) == []
    with zipfile.ZipFile(fmus[which]) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        names = z.namelist()
    units = {u.get("name") for u in root.iter("Unit")}
    variables = list(root.find("ModelVariables"))
    assert variables and all(v.get("description") for v in variables)
    reals = [v.find("Real") for v in variables if v.find("Real") is not None]
    assert reals and all(r.get("unit") in units for r in reals)
    ident = root.find("CoSimulation").get("modelIdentifier")
    assert {f"binaries/linux64/{ident}.so", f"binaries/linux64/{ident}_pythonfmu.so"} <= set(names)
    if which == "solver":
        by_name = {v.get("name"): v for v in variables}
        assert by_name["alpha"].find("Real").get("unit") == "rad"
        assert [f"Cp[{i}]" for i in range(1, 12)] == [n for n in by_name if n.startswith("Cp[")]


def test_estimator_wrong_state_calls(fmus, model_path):
    with FMU(fmus["estimator"], "e") as e:
        _fails(e.do_step, 0.0, H, match="fmi2DoStep in state 'instantiated'")
        e.initialize({"model_path": str(model_path), "ensemble_size": 20})
        _fails(e.set, {"ensemble_size": 30}, match="parameter 'ensemble_size' is fixed")
        _fails(e.call, "enterInitializationMode", match="expected 'instantiated'")
        _fails(e.do_step, 0.0, 0.01, match="differs from the model's forecast step")
        e.do_step(0.0, H)  # still usable after the refused calls
        assert e.integer(["cycle"]) == [1]


def test_estimator_missing_model_and_bad_parameter(fmus, tmp_path, model_path):
    with FMU(fmus["estimator"], "e") as e:
        _fails(e.initialize, {"model_path": str(tmp_path / "no-model")}, match="ArtifactNotFoundError")
    with FMU(fmus["estimator"], "e") as e:  # built without a bundled model and no model_path
        _fails(e.initialize, {}, match="built without a bundled model")
    with FMU(fmus["estimator"], "e") as e:
        _fails(e.initialize, {"model_path": str(model_path), "ensemble_size": 1}, match="ensemble_size")
    with FMU(fmus["estimator"], "e") as e:
        _fails(e.initialize, {"model_path": str(model_path), "variant": "etkf"}, match="variant")


def test_estimator_parameter_errors_name_fmu_values_not_python_ones(fmus, model_path):
    """process_noise_variance −1: the FMU's 'the card's Q' is 0 (a Python None before); a latent list of
    the wrong length prints the numbers (np.float64(…) before)."""
    par = {"model_path": str(model_path), "ensemble_size": 20}
    with FMU(fmus["estimator"], "e") as e:
        err = _fails(e.initialize, {**par, "process_noise_variance": -1.0},
                     match="process_noise_variance: got -1.0, expected a finite number ≥ 0")
    with FMU(fmus["estimator"], "e") as e:
        err2 = _fails(e.initialize, {**par, "initial_latent": "[1, 2]"},
                      match="initial_latent: got [1.0, 2.0], expected 4 finite numbers")
    text = " ".join(err.messages + err2.messages)
    assert "None" not in text and "np." not in text, text


def test_estimator_nan_missing_and_inf_sensors(fmus, model_path):
    with FMU(fmus["estimator"], "e") as e:
        e.initialize({"model_path": str(model_path), "ensemble_size": 30})
        cp = dict(zip(CP, np.linspace(-1.0, 0.5, 11), strict=True))
        e.set({**cp, "Cp[4]": math.nan})
        e.do_step(0.0, H)
        assert e.integer(["n_assimilated"]) == [10]
        assert np.isfinite(e.real(EST + ["innovation_rms"])).all()
        e.set(dict.fromkeys(CP, math.nan))
        e.do_step(H, H)
        assert e.integer(["n_assimilated", "cycle"]) == [0, 2]
        assert math.isnan(e.real(["innovation_rms"])[0]) and np.isfinite(e.real(EST)).all()
        e.set({**cp, "Cp[3]": math.inf})
        _fails(e.do_step, 2 * H, H, match="input Cp[3] = inf")


def _cycles(e: FMU, n: int) -> np.ndarray:
    rows = []
    for k in range(n):
        e.set(dict(zip(CP, 0.1 * np.sin(np.arange(11) + k), strict=True)))
        e.do_step(k * H, H)
        rows.append(e.real(EST))
    return np.array(rows)


def test_estimator_reset_reinstantiation_and_independent_instances(fmus, model_path):
    par = {"model_path": str(model_path), "ensemble_size": 25}
    with FMU(fmus["estimator"], "a") as a, FMU(fmus["estimator"], "b") as b:
        a.initialize({**par, "seed": 0})
        b.initialize({**par, "seed": 7})
        ra, rb = [], []
        for k in range(4):  # interleaved: any shared state would mix the two runs
            for fmu, rows in ((a, ra), (b, rb)):
                fmu.set(dict(zip(CP, 0.1 * np.sin(np.arange(11) + k), strict=True)))
                fmu.do_step(k * H, H)
                rows.append(fmu.real(EST))
        a.call("reset")
        a.initialize({**par, "seed": 0})
        again = _cycles(a, 4)
    with FMU(fmus["estimator"], "c") as c:
        c.initialize({**par, "seed": 0})
        alone = _cycles(c, 4)
    np.testing.assert_array_equal(np.array(ra), alone)
    np.testing.assert_array_equal(again, alone)
    assert not np.allclose(np.array(rb), alone)


def test_solver_out_of_range_parameters(fmus, grid_params):
    with FMU(fmus["solver"], "s") as s:
        _fails(s.initialize, {**grid_params, "reynolds": -5.0}, match="reynolds = -5.0: expected Re > 0")
    with FMU(fmus["solver"], "s") as s:
        _fails(s.initialize, {**grid_params, "motion": "spin"}, match="motion = 'spin'")
    with FMU(fmus["solver"], "s") as s:
        _fails(s.initialize, {**grid_params, "gust_sigma": -0.1}, match="gust.sigma_x")


def test_solver_wrong_state_step_size_and_reset(fmus, grid_params):
    with FMU(fmus["solver"], "s") as s:
        _fails(s.do_step, 0.0, H, match="fmi2DoStep in state 'instantiated'")
        s.initialize(grid_params)
        assert s.real(["dt_solver"])[0] == pytest.approx(H / 4, rel=1e-12)
        assert s.integer(["crop_ny", "crop_nx"]) == [58, 133]
        _fails(s.set, {"dx": 0.02}, match="parameter 'dx' is fixed")
        _fails(s.do_step, 0.0, 0.01, match="differs from the parameter communication_step")
        _fails(s.do_step, H, H, match="but the solver is at t = 0.0")
        s.do_step(0.0, H)
        first = s.real(CP + ["C_L", "alpha"])
        s.call("reset")
        s.initialize(grid_params)
        s.do_step(0.0, H)
        np.testing.assert_array_equal(s.real(CP + ["C_L", "alpha"]), first)
        assert np.isfinite(first).all()


def test_estimator_divergence_is_an_error_with_its_message(fmus, model_path):
    with FMU(fmus["estimator"], "e") as e:
        e.initialize({"model_path": str(model_path), "ensemble_size": 20, "inflation": 1e300})
        e.set(dict(zip(CP, np.linspace(-1.0, 0.5, 11), strict=True)))
        with np.errstate(over="ignore"):  # anomalies ≈ 1e298: finite, but their spread overflows to inf
            err = _fails(e.do_step, 0.0, H, match="NonFiniteEnsembleError")
        assert any("at cycle 1: analysis ensemble spread: inf" in m for m in err.messages)
        _fails(e.do_step, H, H, match="in state 'failed'")


@pytest.mark.parametrize("which", ["solver", "estimator"])
def test_shim_carries_the_exit_guard(fmus, which, tmp_path):
    """The build found pythonfmu's ``pyState`` and compiled the guard against its double release
    at exit (an intermittent 'corrupted double-linked list' abort; docs/cosim.md)."""
    import shutil
    import subprocess

    if shutil.which("nm") is None:
        pytest.skip("binutils nm is not installed (the FMU build needs it; .ci/run installs it, so CI runs this)")
    with zipfile.ZipFile(fmus[which]) as z:
        ident = ET.fromstring(z.read("modelDescription.xml")).find("CoSimulation").get("modelIdentifier")
        (tmp_path / "shim.so").write_bytes(z.read(f"binaries/linux64/{ident}.so"))
    symbols = subprocess.run(["nm", str(tmp_path / "shim.so")], capture_output=True, text=True).stdout
    assert "forget_pystate" in symbols


def _bad_output(tmp_path: Path, case: str) -> Path:
    """An output file that cannot be written: in a folder that does not exist, under a file, or a folder."""
    if case == "missing folder":
        return tmp_path / "no-such-folder" / "field.npy"
    if case == "under a file":
        (tmp_path / "a-file").write_text("x")
        return tmp_path / "a-file" / "field.npy"
    (tmp_path / "a-folder.npy").mkdir()
    return tmp_path / "a-folder.npy"


@pytest.mark.parametrize("case", ["missing folder", "under a file", "a folder"])
@pytest.mark.parametrize("which,name", [("solver", "crop_file"), ("estimator", "vorticity_file"),
                                        ("estimator", "vorticity_std_file")])
def test_an_unwritable_output_file_is_one_named_error_before_any_work(fmus, grid_params, model_path, tmp_path,
                                                                    which, name, case):
    """fmi2ExitInitializationMode fails with one line naming the parameter and its value, before the
    solver's start state or the estimator's model load; no traceback, nothing written."""
    path = _bad_output(tmp_path, case)
    before = sorted(tmp_path.rglob("*"))
    par = grid_params if which == "solver" else {"model_path": str(model_path), "ensemble_size": 20}
    if which == "estimator" and name == "vorticity_std_file":
        par = {**par, "vorticity_file": str(tmp_path / "mean.npy")}  # the mean beside is fine
    with FMU(fmus[which], "u") as u:
        err = _fails(u.initialize, {**par, name: str(path)}, match=f"{name}: got {str(path)!r}, expected ")
    text = "\n".join(err.messages)
    assert "Traceback" not in text and "tmp" not in text.replace(str(tmp_path), ""), text
    assert sorted(tmp_path.rglob("*")) == before  # nothing written, no folder made


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
@pytest.mark.parametrize("which,name", [("solver", "crop_file"), ("estimator", "vorticity_file")])
def test_an_output_file_in_a_read_only_folder_is_one_named_error(fmus, grid_params, model_path, tmp_path,
                                                                which, name):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    par = grid_params if which == "solver" else {"model_path": str(model_path), "ensemble_size": 20}
    try:
        with FMU(fmus[which], "u") as u:
            _fails(u.initialize, {**par, name: str(folder / "f.npy")}, match="is not writable")
    finally:
        folder.chmod(0o755)
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize("which,name", [("solver", "crop_file"), ("estimator", "vorticity_file")])
def test_an_output_folder_removed_mid_run_is_one_named_error_and_no_leftover(fmus, grid_params, model_path,
                                                                            tmp_path, which, name):
    """Written at initialisation, then the folder goes: the next write fails with the parameter's
    name (no traceback naming a temporary file); a name without ``.npy`` is written as named."""
    import shutil

    folder = tmp_path / "out"
    folder.mkdir()
    path = folder / "field"  # no suffix: np.save must not append one
    par = grid_params if which == "solver" else {"model_path": str(model_path), "ensemble_size": 20}
    with FMU(fmus[which], "u") as u:
        u.initialize({**par, name: str(path)})
        assert [p.name for p in folder.iterdir()] == ["field"] and np.load(path).dtype == np.float32
        shutil.rmtree(folder)
        err = _fails(u.do_step, 0.0, H, match=f"{name}: got {str(path)!r}, expected a file in an existing, "
                     "writable folder (empty: not written): writing it failed (No such file or directory)")
    assert "Traceback" not in "\n".join(err.messages)
