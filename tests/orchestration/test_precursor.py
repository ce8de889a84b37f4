"""The precursor states shipped in solver_fmu/resources/precursor/ serve the shipped model's
default co-simulation case (``make run``): found by digest on an empty cache, and steady under
the current solver (fast), equal to what the solver computes from rest (slow). Rewrite them with
``make precursor`` when these fail."""

import json
from pathlib import Path

import numpy as np
import pytest

import solver_fmu.run as run
import solver_fmu.shipped as shipped
from orchestration.cosim_cli import DEFAULT_MODEL
from orchestration.precursor import case_config, main, write
from solver_fmu.config import SolverConfig
from solver_fmu.solver import Solver

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / DEFAULT_MODEL
REGENERATE = "rewrite them: make precursor"


@pytest.fixture(scope="module")
def case():
    if not (MODEL / "card.json").is_file():
        pytest.fail(f"the shipped model {MODEL} is missing")
    return case_config(MODEL)


def test_the_shipped_models_case_starts_from_the_shipped_precursor_and_it_is_steady(case, tmp_path, monkeypatch):
    monkeypatch.setattr(run, "cache_dir", lambda: tmp_path)  # an empty precursor cache
    monkeypatch.setattr(run, "_march", lambda *a, **k: pytest.fail(
        f"make run's case computes its precursor ({a[2]}): the shipped states do not match; {REGENERATE}"))
    solver = run.start_state(Solver(case))
    assert not any(tmp_path.iterdir())  # nothing computed, nothing cached
    # steady under this solver: one communication step changes C_D by 1.4e-6 (relative); a solver
    # whose physics changed does not keep it (Re 100.5 instead of 100: 4.4e-3, the Roma kernel: 3.7e-2)
    cd0 = solver.coefficients()[1]
    solver.advance(solver.interval)
    cd1 = solver.coefficients()[1]
    assert abs(cd1 - cd0) < 1e-4 * abs(cd0), (f"the shipped precursor is not steady under this solver "
                                              f"(C_D {cd0:.6f} → {cd1:.6f}); {REGENERATE}")


def test_the_shipped_states_are_small():
    files = sorted(shipped.SHIPPED.glob("steady_*.npz"))
    assert len(files) == 2, files
    assert sum(f.stat().st_size for f in files) < 3e6


def test_the_writer_refuses_a_missing_model(tmp_path, capsys):
    assert main(["--model", str(tmp_path / "none"), "--out", str(tmp_path)]) == 2
    assert "no model card" in capsys.readouterr().err


@pytest.mark.slow
def test_the_shipped_states_are_what_the_solver_computes(tmp_path):
    """Recompute both states from rest (≈ 45 s on one core) and compare them with the shipped ones."""
    for new in write(MODEL, tmp_path, progress=False):
        with np.load(new) as a, np.load(shipped.SHIPPED / new.name) as b:
            assert sorted(a.files) == sorted(b.files)
            for k in a.files:
                if k == "config":  # the same config (its JSON may gain fields, e.g. a version)
                    assert SolverConfig.from_dict(json.loads(str(a[k]))) == \
                        SolverConfig.from_dict(json.loads(str(b[k])))
                elif k == "wake_blobs":  # rows (x, y, Γ, u, v)
                    _assert_same_blobs(a[k], b[k])
                elif a[k].dtype.kind == "f":
                    assert np.allclose(a[k], b[k], rtol=1e-9, atol=1e-12 * np.abs(b[k]).max()), k
                else:
                    assert a[k] == b[k], k


def _assert_same_blobs(a, b):
    """The far-wake blobs as the same flow: every circulation Γ to 1e-9, and the positions and
    velocities of the blobs that carry circulation. A blob merged from nodes of round-off vorticity
    (|Γ| < 1e-30 of the largest, e.g. 1e-112) has a centroid the round-off decides: on another CPU
    it lands elsewhere (seen: 3 of 2018 blobs moved by up to 0.07 while ω agreed to 1e-13)."""
    assert a.shape == b.shape
    g = np.abs(b[:, 2]).max()
    assert np.allclose(a[:, 2], b[:, 2], rtol=1e-9, atol=1e-12 * g), "wake_blobs Γ"
    live = np.abs(b[:, 2]) > 1e-30 * g
    for col, name in ((0, "x"), (1, "y"), (3, "u"), (4, "v")):
        assert np.allclose(a[live, col], b[live, col], rtol=1e-9, atol=1e-12 * np.abs(b[:, col]).max()), \
            f"wake_blobs {name}"

