"""The solver + estimator pair under Ecos (ecospy), a third importer beside fmpy and libcosim: its
fixed-step algorithm is Jacobi, so its solver outputs equal the fmpy master's and its estimator
outputs the fmpy master's ``order="jacobi"`` run, to 1e−12 (libcosim: test_cosim.py)."""

import json
from pathlib import Path

import numpy as np
import pytest

from orchestration.master import CP, EST, CosimCase, run, solver_parameters

STEPS = 4
_CARD = json.loads((Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json").read_text())
H = _CARD["forecast"]["dt"]


def _case(**kw):
    base = dict(t_final=STEPS * H, start="rest", substeps=4, ensemble_size=30, field_every=2, sensor_noise=False)
    return CosimCase(**{**base, **kw})


def test_ecos_pair_is_jacobi_with_a_one_step_lag(fmus, model_path):
    pytest.importorskip("ecospy", reason="ecospy is in the dev extra (make setup installs it)")
    from orchestration.ecos_master import run_pair

    jac = run(fmus["solver"], fmus["estimator"], _case(order="jacobi"), model_path=model_path)
    sp = solver_parameters(_case(), jac.card, H, "")  # the run's card summary: the fixture's grid
    ep = {"model_path": str(Path(model_path).resolve()), "ensemble_size": 30}
    ec = run_pair(fmus["solver"], fmus["estimator"], sp, ep, H, STEPS, {"solver": CP + ["C_L"], "estimator": EST})
    np.testing.assert_allclose(ec["solver"][:, :11], jac.truth["Cp"][1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ec["solver"][:, 11], jac.truth["C_L"][1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ec["estimator"], np.column_stack([jac.estimate[q][1:] for q in EST]), rtol=0, atol=1e-12)
