"""Sensor Cp accuracy (issue 17 part 3), slow tier: grid convergence of every sensor's Cp on
Δx = 0.04 / 0.02 / 0.01 for the steady airfoil at α = 0 and 10° and for the Fig. 4 gust passage
t ∈ [0.8, 1.6]; the Δx = 0.01 runs exceed CI's budget and are a stored reference
(tests/fixtures/wall_pressure_dx001.json, made by ``python -m bench.wall_pressure reference``,
docs/journal/2026-12-15-wall-pressure.md); the upper/lower symmetry of the steady α = 0 sensors."""

import json
from pathlib import Path

import numpy as np
import pytest

from bench.wall_pressure import STUDY_DT, case_run, observed_orders
from solver_fmu.bodies import PAPER_SENSORS

pytestmark = pytest.mark.slow

REFERENCE = Path(__file__).resolve().parents[1] / "fixtures" / "wall_pressure_dx001.json"
CASES = ("steady0", "steady10", "fig4")


@pytest.fixture(scope="module")
def reference():
    data = json.loads(REFERENCE.read_text())
    assert data["dx"] == 0.01 and data["dt_fig4"] == STUDY_DT
    assert data["sensor_fractions"] == list(PAPER_SENSORS)
    return data


@pytest.fixture(scope="module")
def grids(reference):
    """case → (Cp on Δx = 0.04, 0.02, 0.01), each (instants, 11), and the Δx = 0.02 runs."""
    out, runs = {}, {}
    for case in CASES:
        coarse, mid = (case_run(case, dx, np.asarray(PAPER_SENSORS), forces=False) for dx in (0.04, 0.02))
        ref = reference["cases"][case]
        if case == "fig4":  # the same instants (a steady case has one, at its own relaxation time)
            assert np.allclose(mid["t"], ref["t"], atol=1e-9) and np.allclose(coarse["t"], ref["t"], atol=1e-9)
        out[case] = tuple(np.asarray(r) for r in (coarse["sensors"], mid["sensors"], ref["sensors"]))
        runs[case] = mid
    return out, runs


def test_the_reference_is_the_solver_sensor_rule_on_the_fine_grid(reference):
    """The stored reference is small, complete and records how it was made."""
    assert REFERENCE.stat().st_size < 16_000
    for case in CASES:
        cp = np.asarray(reference["cases"][case]["sensors"])
        assert cp.shape[1] == 11 and np.isfinite(cp).all()
    assert len(reference["cases"]["fig4"]["t"]) == 34  # t = 0.8 … 1.592 every 0.024
    assert "command" in reference and "commit" in reference


def test_steady_zero_incidence_sensors_are_mirror_symmetric(grids):
    _, runs = grids
    cp = np.asarray(runs["steady0"]["sensors"])[0]
    asym = np.abs(cp - cp[::-1]).max() / np.abs(cp).max()
    print(f"steady α = 0, Δx = 0.02: Cp {np.round(cp, 4)}; asymmetry {asym:.1e}")
    assert asym < 1e-10


def test_the_coarse_runs_reproduce_the_reference_study(grids, reference):
    """The Δx = 0.01 reference is only comparable while the solver still gives the study's
    Δx = 0.04 and 0.02 values; if this fails the solver changed: regenerate the reference
    (docs/journal/2026-12-15-wall-pressure.md, ≈ 30 min on one core)."""
    for case in CASES:
        c04, c02, _ = grids[0][case]
        for dx, c in (("0.04", c04), ("0.02", c02)):
            ref = np.asarray(reference["cases"][case]["coarse"][dx])
            err = np.abs(c - ref).max() / np.abs(ref).max()
            assert err < 1e-6, f"{case} Δx = {dx}: Cp differs from the reference study by {err:.1e} of max|Cp|"


# The grid study of 2026-12-15 (docs/journal/2026-12-15-wall-pressure.md): orders per sensor 1 … 11
MISSED = {
    "steady0": "orders 0.80 −1.58 2.20 −0.14 −0.41 1.13 −0.41 −0.14 2.20 −1.58 0.80 (sensors 1 … 11); "
               "leading-edge Cp 1.152 / 1.322 / 1.400 on Δx = 0.04 / 0.02 / 0.01",
    "steady10": "orders 2.38 2.66 0.89 4.59 −3.75 −0.21 1.46 2.08 2.74 −0.07 −1.23 (sensors 1 … 11); "
                "leading-edge Cp 0.852 / 0.760 / 0.866 on Δx = 0.04 / 0.02 / 0.01",
    "fig4": "orders 1.13 1.03 0.49 0.97 0.34 2.21 1.82 1.75 1.56 1.47 1.09 (sensors 1 … 11): sensors 3–5, the "
            "suction side from x ≈ 0.5 to the suction peak, below 1",
}


@pytest.mark.parametrize("case", [pytest.param(c, marks=pytest.mark.xfail(raises=AssertionError, strict=True, reason=(
    f"goal missed: no first-order convergence of every sensor — {MISSED[c]}. The leading edge (radius 0.016) "
    "and the trailing edge are below the grid scale up to Δx = 0.01, and the probes at 2Δx and 3Δx move "
    "relative to the grid lines as Δx halves; averaging Cp along the arc over ±0.02…0.08 or ±1…2Δx does "
    "not restore it (docs/journal/2026-12-15-wall-pressure.md)"))) for c in CASES])
def test_every_sensor_cp_converges_at_first_order_or_better(grids, case):
    """Observed order log2(‖Cp₀.₀₄ − Cp₀.₀₂‖ / ‖Cp₀.₀₂ − Cp₀.₀₁‖) per sensor, norms over the
    window's instants, at least 1 for every sensor."""
    c04, c02, c01 = grids[0][case]
    p = observed_orders(c04, c02, c01)
    d1 = np.sqrt(np.mean((c04 - c02) ** 2, axis=0))
    d2 = np.sqrt(np.mean((c02 - c01) ** 2, axis=0))
    print(f"{case}: orders per sensor {np.round(p, 2)}; ‖ΔCp‖ 0.04→0.02 {np.round(d1, 3)}, "
          f"0.02→0.01 {np.round(d2, 3)}; leading edge (sensor 6) {[round(float(c[0, 5]), 3) for c in (c04, c02, c01)]}")
    assert np.all(p >= 1.0), p
