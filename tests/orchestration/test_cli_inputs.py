"""Bad command-line input is refused with one line before any work (issue 31): ranges of the
signal table (FMI Integer is 32-bit), the case's physics, output names and paths."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from orchestration.cli import main

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny"


@pytest.fixture()
def dummy(tmp_path):
    """A model folder and FMU files that must never be opened: the checks come first."""
    model = tmp_path / "model"
    shutil.copytree(FIXTURE, model)
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    for n in ("LatentGustSolver", "LatentGustEstimator"):
        (fmus / f"{n}.fmu").write_bytes(b"not a zip: opening it would fail with BadZipFile")
    return model, fmus, tmp_path


@pytest.mark.parametrize("flag, value, named", [
    ("--ensemble", "4294967298", "ensemble_size"),  # wrapped to M = 2 by the 32-bit FMI Integer
    ("--ensemble", "10001", "ensemble_size"),
    ("--ensemble", "1", "ensemble_size"),
    ("--seed", "4294967295", "filter_seed"),  # reported as −1
    ("--seed", "-1", "filter_seed"),
    ("--dropout", "2", "dropout"),
    ("--sigma", "0", "sigma"),
    ("--K", "nan", "K"),
    ("--Dy", "inf", "Dy"),
    ("--noise-variance", "0", "noise_variance"),
    ("--field-every", "0", "field_every"),
])
def test_cosim_refuses_out_of_range_values_in_one_line(dummy, capsys, flag, value, named):
    model, fmus, tmp = dummy
    code = main(["cosim", "--model", str(model), "--fmus", str(fmus), "--out", str(tmp / "r"), flag, value])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.startswith("latentgust cosim: error:") and named in err, err
    assert "\n" not in err and "Traceback" not in err and "BadZipFile" not in err
    assert not list(tmp.glob("r*"))
