"""The shipped model (what `make run` co-simulates with) loads, and its card carries the solver's
own grid: crop coordinates, sensor fractions, Re and Δx equal what the solver builds for the
paper's cases (the card copies them from the dataset, never re-derives them)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from estimator_fmu.artifact import load_model
from latentgust_contract.card import SHIPPED_MODEL
from solver_fmu.cases import FIG5
from solver_fmu.config import SolverConfig
from solver_fmu.solver import Solver

SHIPPED = Path(__file__).resolve().parents[1] / SHIPPED_MODEL


@pytest.fixture(scope="module")
def model():
    return load_model(SHIPPED)


def test_shipped_model_grid_is_the_solvers(model):
    cfg = FIG5()
    solver = Solver(cfg)
    grid = model.card["grid"]
    assert grid["reynolds"] == cfg.reynolds and grid["dx"] == cfg.dx
    np.testing.assert_array_equal(model.crop_x, solver.crop_x)
    np.testing.assert_array_equal(model.crop_y, solver.crop_y)
    np.testing.assert_allclose(model.sensor_fractions, solver.sensor_fractions, rtol=0, atol=1e-12)
    assert model.card["forecast"]["dt"] == pytest.approx(cfg.store_interval, rel=0.05)
    # the data was made with the solver's default wake rule (the far-wake buffer), so `make run`
    # drives the solver FMU with the rule the model learned
    assert grid["wake"] == dataclasses.asdict(cfg.wake) and cfg.wake == SolverConfig().wake is not None


def test_shipped_model_card_states_its_split_and_metrics(model):
    split = model.card["split"]
    ids = [set(split[k]) for k in ("train", "validation", "test")]
    assert all(ids) and not (ids[0] & ids[1] or ids[0] & ids[2] or ids[1] & ids[2])
    test = model.card["metrics"]["test"]
    assert set(test["cases"]) == ids[2] and np.isfinite(test["epsilon_mean"])


def test_the_makefile_runs_the_shipped_model_of_the_contract():
    """`make run` and every CLI default name one model: the Makefile's MODEL is the contract's."""
    import re

    make = (Path(__file__).resolve().parents[1] / "Makefile").read_text()
    assert re.search(r"^MODEL\s*\?=\s*(\S+)$", make, re.M).group(1) == SHIPPED_MODEL
