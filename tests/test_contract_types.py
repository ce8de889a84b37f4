"""The typed contract (issue 28): every contract type round-trips, the signal table is what the FMUs
register and what the settings, the case and the flags default to, the card summary carries the
solver's body, the FMU base's state table guards every call, and the master imports neither unit."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from latentgust_contract import fmu as base
from latentgust_contract.card import SHIPPED_MODEL, Card, CardSummary
from latentgust_contract.case import CaseError, CosimCase, add_flags, flag_values
from latentgust_contract.errors import ContractError
from latentgust_contract.geometry import naca0012_outline, nearest_column
from latentgust_contract.settings import EstimatorSettings
from latentgust_contract.signals import ESTIMATOR, ESTIMATOR_BY_NAME, SOLVER, Range, Signal

ROOT = Path(__file__).resolve().parents[1]
CARDS = [ROOT / "tests" / "fixtures" / "model-tiny" / "card.json", ROOT / SHIPPED_MODEL / "card.json"]


def _card(path: Path) -> dict:
    assert path.is_file(), f"{path}: both cards are committed (the fixture and the shipped model)"
    return json.loads(path.read_text())


# -- round trips ------------------------------------------------------------------------------
@pytest.mark.parametrize("path", CARDS, ids=["tiny", "shipped"])
def test_card_and_summary_round_trip(path):
    raw = _card(path)
    card = Card.from_dict(raw)
    s = card.summary
    assert CardSummary.from_json(s.to_json()) == s
    assert CardSummary.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    assert Card.from_dict(json.loads(json.dumps(raw))) == card
    assert (s.crop_ny, s.crop_nx) == card.field_shape == tuple(raw["architecture"]["field_shape"])
    assert s.dt == raw["forecast"]["dt"] and list(s.cp_std) == raw["normalisation"]["cp"]["std"]
    own = dataclasses.replace(s, pivot=(0.3, 0.01), body_outline=((1.0, 0.0), (0.0, 0.1), (0.0, -0.1)),
                              wake={"buffer": 0.5})  # a card that stored its own body and wake
    assert CardSummary.from_json(own.to_json()) == own and own.body_outline != s.body_outline


def test_settings_and_case_round_trip():
    s = EstimatorSettings(ensemble_size=17, slices=(0.5, -0.3), initial_latent=(0.1, 0.2), process_noise_variance=0.01)
    assert EstimatorSettings.from_json(s.to_json()) == s
    c = CosimCase(slices=(0.5, 1.1), grid={"reynolds": 100.0, "dx": 0.02, "domain": [-2, 4, -2, 2],
                                           "crop": [-1.5, 3.3, -1.2, 1.2], "wake": None},
                  solver_parameters={"gust": False}, ensemble_size=31, piv="none")
    assert CosimCase.from_json(c.to_json()) == c
    assert CosimCase.from_json(CosimCase().to_json()) == CosimCase()
    with pytest.raises(CaseError, match="only the fields"):
        CosimCase.from_dict({**CosimCase().to_dict(), "ensemble": 3})


def test_signal_rows_are_frozen_and_name_their_elements():
    row = ESTIMATOR_BY_NAME["omega_slice"]
    assert row.names[:2] == ("omega_slice[1,1]", "omega_slice[1,2]") and len(row.names) == 3 * 120
    assert row.element_description((2, 5)).startswith("measured vorticity on slice 2 (x = slice_x[2]) at crop row 5")
    assert dataclasses.replace(row) == row and hash(row) == hash(dataclasses.replace(row))
    with pytest.raises(dataclasses.FrozenInstanceError):
        row.default = 1.0
    with pytest.raises(ContractError, match="causality"):
        Signal("x", "Real", "sideways", "fixed")


# -- one default, one range ------------------------------------------------------------------------
def test_defaults_and_ranges_come_from_the_table():
    settings, case = EstimatorSettings(), CosimCase()
    for row in ESTIMATOR:
        if row.default is not None and row.range is not None:
            row.check(row.default)  # every default is inside its own range
        if row.setting and row.setting != "process_noise_variance":
            assert getattr(settings, row.setting) == row.default, row.name
        if row.case and row.case != "field_every":
            assert getattr(case, row.case) == row.default, row.name
    assert settings.ensemble_size == case.ensemble_size == ESTIMATOR_BY_NAME["ensemble_size"].default == 200
    lo, hi = ESTIMATOR_BY_NAME["ensemble_size"].range.lo, ESTIMATOR_BY_NAME["ensemble_size"].range.hi
    for bad in (lo - 1, hi + 1, 3.0, True):
        with pytest.raises(ContractError, match="ensemble_size"):
            EstimatorSettings(ensemble_size=bad)
        with pytest.raises(CaseError, match="ensemble_size"):
            CosimCase(ensemble_size=bad)


def test_range_text_and_bounds():
    r = Range(0.0, 1.0, open_lo=True)
    assert not r.contains(0.0) and r.contains(1.0) and not r.contains(float("nan"))
    assert r.text() == "a finite number in (0, 1]"


def test_flags_are_generated_from_the_table():
    p = argparse.ArgumentParser()
    add_flags(p)
    args = p.parse_args(["--ensemble", "30", "--no-model-error", "--seed", "7"])
    kw = flag_values(args)
    assert kw["ensemble_size"] == 30 and kw["model_error"] is False and kw["filter_seed"] == 7
    assert CosimCase(**kw).ensemble_size == 30
    assert flag_values(p.parse_args([])) == {s.case: getattr(CosimCase(), s.case) for s in ESTIMATOR if s.flag}
    with pytest.raises(ValueError, match="--nope"):
        add_flags(argparse.ArgumentParser(), "--nope")


# -- what the FMUs register -----------------------------------------------------------------------
@pytest.mark.parametrize("which", ["solver", "estimator"])
def test_fmu_variables_are_the_signal_table(which):
    if which == "solver":
        from solver_fmu.fmu.latentgust_solver import LatentGustSolver as Slave
        table = SOLVER
    else:
        from estimator_fmu.fmu.latentgust_estimator import LatentGustEstimator as Slave
        table = ESTIMATOR
    slave = Slave(instance_name="t")
    registered = [(v.name, v.causality.name, type(v).__name__) for v in slave.vars.values()]
    expected = [(n, s.causality, s.type) for s in table for n in s.names]
    assert registered == expected
    assert all(Slave.units[n] == s.unit for s in table for n in s.names)


# -- the body and the slice rule ---------------------------------------------------------------------
@pytest.mark.parametrize("path", CARDS, ids=["tiny", "shipped"])
def test_summary_body_is_the_solvers(path):
    from solver_fmu.bodies import make_body
    from solver_fmu.config import BodyConfig, MotionConfig

    s = CardSummary.from_card(_card(path))
    np.testing.assert_allclose(np.asarray(s.body_outline), make_body(BodyConfig(), s.dx).points, rtol=0, atol=1e-13)
    assert s.pivot == MotionConfig().pivot
    for dx in (0.01, 0.05):
        np.testing.assert_allclose(naca0012_outline(dx), make_body(BodyConfig(), dx).points, rtol=0, atol=1e-13)


def test_nearest_column_is_the_slice_rule():
    from estimator_fmu.observations import slice_mask

    x = np.round(np.arange(-1.5, 3.3, 0.02), 12)
    y = np.arange(3) * 0.02
    for xv in (-1.5, -0.3, 0.5, 1.1, 2.005, 3.28, -1.49):
        col = nearest_column(x, xv)
        assert col == int(np.argmin(np.abs(x - xv)))
        assert np.flatnonzero(slice_mask(x, y, [xv]).any(axis=0)).tolist() == [col]
    assert nearest_column(x, 3.29) is None and nearest_column(x, -1.51) is None
    assert nearest_column([0.0, 0.5, 1.0], 0.25) == 0  # a tie: the first node, as numpy's argmin


# -- the FMU base's state machine ---------------------------------------------------------------------
class _Toy(base.ContractSlave):
    signals = (Signal("gain", "Real", "parameter", "fixed", "1", "a gain", 2.0),
               Signal("u", "Real", "input", "continuous", "1", "input", 0.0),
               Signal("y", "Real", "output", "discrete", "1", "output", 0.0))
    package = "tests"

    def setup(self):
        self.values = {"u": 0.0, "y": 0.0}

    def initialise(self):
        if self.p["gain"] < 0:
            raise ValueError("negative gain")

    def step(self, t, h):
        if h <= 0:
            raise base.Refused(f"step {h} ≤ 0")
        self.values["y"] = self.p["gain"] * self.values["u"]


def _messages(slave):
    return [m[0] if isinstance(m, tuple) else getattr(m, "msg", str(m)) for m in slave.log_queue]


def test_fmu_base_guards_every_call_by_the_state_table():
    t = _Toy(instance_name="toy")
    refs = {v.name: r for r, v in t.vars.items()}
    assert t.do_step(0.0, 1.0) is False and t._state == base.INSTANTIATED
    t.enter_initialization_mode()
    t.set_real([refs["gain"]], [3.0])
    t.exit_initialization_mode()
    assert t._state == base.STEPPING
    t.set_real([refs["gain"], refs["u"]], [5.0, 2.0])  # the parameter is refused, the input taken
    assert t.do_step(0.0, 0.0) is False and t._state == base.STEPPING  # refused: state kept
    assert t.do_step(0.0, 1.0) is True and t.get_real([refs["y"]]) == [6.0]
    t.enter_initialization_mode()  # wrong state: refused
    text = " | ".join(str(m) for m in t.log_queue)
    assert "fmi2DoStep in state 'instantiated': expected step mode" in text
    assert "parameter 'gain' is fixed" in text and "step 0.0 ≤ 0" in text
    assert "fmi2EnterInitializationMode in state 'step mode': expected 'instantiated'" in text
    bad = _Toy(instance_name="bad")
    bad.enter_initialization_mode()
    bad.p["gain"] = -1.0
    bad.exit_initialization_mode()
    assert bad._state == base.FAILED and bad.do_step(0.0, 1.0) is False
    assert "Traceback" in " ".join(str(m) for m in bad.log_queue)  # a bug (not a named error): traceback shown
    assert set(base.TRANSITIONS) == {"fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2DoStep",
                                     "fmi2SetParameter"}


# -- the master reaches the units only through FMI -----------------------------------------------------
def test_master_imports_neither_unit_package():
    tree = ast.parse((ROOT / "orchestration" / "master.py").read_text())
    mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not {m for m in mods if m.split(".")[0] in ("solver_fmu", "estimator_fmu")}


def test_contract_imports_only_the_standard_library():
    import sys

    for path in (ROOT / "latentgust_contract").glob("*.py"):
        tree = ast.parse(path.read_text())
        for n in ast.walk(tree):
            names = [a.name for a in n.names] if isinstance(n, ast.Import) else \
                [n.module] if isinstance(n, ast.ImportFrom) and n.level == 0 and n.module else []
            for m in names:
                top = m.split(".")[0]
                assert top in sys.stdlib_module_names or (path.name == "fmu.py" and top == "pythonfmu"), (path, m)


@pytest.mark.parametrize("edit", [
    lambda g: g["crop"].__setitem__(1, g["crop"][1] + 0.5),  # a wider crop than the nodes: a new precursor
    lambda g: g["crop"].__setitem__(2, g["crop"][2] - 0.1),
    lambda g: g.__setitem__("dx", g["dx"] * 2),
], ids=["x_max", "y_min", "dx"])
def test_check_card_refuses_a_crop_that_disagrees_with_its_nodes(edit):
    """issue 31 §5: grid.crop, grid.dx and the crop nodes grid.x/grid.y are one grid."""
    from estimator_fmu.artifact import check_card
    from estimator_fmu.errors import ArtifactSchemaError

    raw = _card(CARDS[0])
    check_card(raw)
    edit(raw["grid"])
    with pytest.raises(ArtifactSchemaError, match="crop"):
        check_card(raw)


def test_every_row_of_the_bad_input_table_names_a_test_that_exists():
    """docs/contract.md's 'Bad input → the named error': each row cites ``file::test`` (``::test`` = the
    file before it); each is a test function of that file, so the table cannot cite a test that is gone."""
    import re

    text = (ROOT / "docs" / "contract.md").read_text()
    section = text[text.index("## Bad input → the named error"):]
    section = section[:section.index("\n## ", 1)]
    rows = [r for r in section.splitlines() if r.startswith("| ") and not r.startswith("| bad input")]
    assert len(rows) >= 40
    for row in rows:
        refs = [ref for ref in re.findall(r"`([^`]+)`", row.rstrip(" |").split(" | ")[-1]) if "::" in ref]
        assert refs, f"row without a test: {row}"
        current = None
        for ref in refs:
            file, name = ref.split("::")
            current = file or current
            source = (ROOT / "tests" / current).read_text()
            assert re.search(rf"^def {re.escape(name)}\(", source, re.M), f"{current}::{name} (row: {row[:60]}…)"
