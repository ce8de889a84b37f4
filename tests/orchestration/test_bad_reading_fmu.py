"""Issue 25's row: one Cp = 1e6 on one sensor for one step, through the estimator FMU (fmpy), with
the shipped model. Before: C_L_mean froze at −22.55 with std 1e−13 for ever and every call was
fmi2OK. Now the reading is dropped (n_rejected = 1, fmi2Warning with the reason logged) and the
estimate stays within its spread of the run without the fault."""

from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL
from orchestration.fmi import FMU
from orchestration.master import CP

MODEL = Path(__file__).resolve().parents[2] / SHIPPED_MODEL
M, CYCLES, AT, SENSOR = 40, 30, 10, 3


def _run(fmu_path, ys):
    rows = []
    with FMU(fmu_path, "e") as e:
        e.initialize({"model_path": str(MODEL), "ensemble_size": M, "seed": 2})
        h = e.real(["model_dt"])[0]
        for k, y in enumerate(ys):
            e.set(dict(zip(CP, y, strict=True)))
            before = len(e.messages)
            status = e.fmu.fmi2DoStep(e.fmu.component, k * h, h, 1)  # the raw status (FMU.do_step raises > warning)
            cl = e.real(["C_L_mean", "C_L_std"])
            rej, st = e.integer(["n_rejected", "ensemble_status"])
            rows.append((status, *cl, rej, st, e.messages[before:]))
    return rows


def test_one_cp_of_1e6_is_dropped_with_a_warning_and_the_estimate_stays(fmus):
    from estimator_fmu.artifact import load_model

    model = load_model(MODEL)
    cp0 = model.denormalise("cp", np.zeros(11))  # the card's mean Cp, with noise of σ² = 1e-4
    sd = 1e-2 * np.asarray(model.card["normalisation"]["cp"]["std"], float)
    ys = cp0 + sd * np.random.default_rng(4).standard_normal((CYCLES, 11))
    bad = ys.copy()
    bad[AT, SENSOR] = 1e6
    clean, faulted = _run(fmus["estimator"], ys), _run(fmus["estimator"], bad)
    assert [r[0] for r in clean] == [0] * CYCLES  # fmi2OK throughout
    assert [r[0] for r in faulted] == [0] * AT + [1] + [0] * (CYCLES - AT - 1)  # fmi2Warning at the fault
    assert faulted[AT][3] == 1 and sum(r[3] for r in faulted) == 1
    assert any("rejected" in m for m in faulted[AT][5])
    for c, f in zip(clean, faulted, strict=True):
        assert f[4] == 0 and np.isfinite(f[1]) and abs(f[1] - c[1]) <= c[2], (c, f)
