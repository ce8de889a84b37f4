"""The cross-check folders (FMI Cross-Check layout, orchestration/crosscheck.py): each is complete
and fmpy re-simulating it from its own files reproduces ``<Model>_ref.csv`` (the sensor's reference
is the NumPy transcription of its draw, the solver's the library's run of the FMU's default case
from the shipped precursor, the estimator's fmpy's build-time run)."""

import numpy as np
import pytest

from orchestration.crosscheck import build_cross_check, read_opt, resimulate


@pytest.fixture(scope="module")
def folders(fmus, bundled_estimator, tmp_path_factory):
    root = tmp_path_factory.mktemp("cross-check")
    return {d.name: d for d in build_cross_check(root, {"sensor": fmus["sensor"], "solver": fmus["solver"],
                                                        "estimator": bundled_estimator})}


def test_an_estimator_without_a_bundled_model_gets_no_folder(fmus, tmp_path):
    assert build_cross_check(tmp_path, {"estimator": fmus["estimator"]}) == []


def test_a_solver_whose_precursor_is_not_at_hand_gets_no_folder(fmus, tmp_path, monkeypatch, capsys):
    import solver_fmu.run

    monkeypatch.setattr(solver_fmu.run, "precursor_ready", lambda solver: False)
    assert build_cross_check(tmp_path, {"solver": fmus["solver"]}) == []
    assert "make precursor" in capsys.readouterr().err


@pytest.mark.parametrize("model", ["LatentGustSensor", "LatentGustSolver", "LatentGustEstimator"])
def test_resimulating_a_folder_reproduces_its_reference(folders, model):
    assert model in folders, f"no {model} folder was built (see the build's warning)"
    d = folders[model]
    assert d.parts[-6:] == ("2.0", "cs", "linux64", "LatentGust", "0.1.0", model)
    names = {p.name for p in d.iterdir()}
    assert {f"{model}.fmu", f"{model}_ref.csv", f"{model}_in.csv", f"{model}_ref.opt", "ReadMe.txt"} <= names
    opt = read_opt(d / f"{model}_ref.opt")
    ref, res = resimulate(d)
    assert len(ref) == len(res) == round((opt["StopTime"] - opt["StartTime"]) / opt["StepSize"]) + 1
    for name in ref.dtype.names:
        a, b = np.asarray(ref[name], float), np.asarray(res[name], float)
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
        np.testing.assert_allclose(a[~np.isnan(a)], b[~np.isnan(b)], rtol=1e-12, atol=1e-14, err_msg=name)
    assert np.isfinite(np.asarray(ref[ref.dtype.names[1]], float)[1:]).all()
