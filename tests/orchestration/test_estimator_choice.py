"""``latentgust cosim --estimator``: auto (the default) takes the C unit when it is built and the case
is pressure only, the Python unit otherwise; an explicit choice is kept."""

from __future__ import annotations

import pytest

from latentgust_contract.case import CosimCase
from orchestration.cosim_cli import pick_estimator


@pytest.fixture
def with_native(tmp_path):
    (tmp_path / "LatentGustEstimatorC.fmu").write_bytes(b"")
    return tmp_path


def test_auto_takes_the_native_unit_for_a_pressure_only_case(with_native):
    assert pick_estimator("auto", CosimCase(), with_native) == "native"


@pytest.mark.parametrize("case", [CosimCase(slices=1), CosimCase(piv="full"), CosimCase(field_std=True)],
                         ids=["slices", "piv", "field_std"])
def test_auto_takes_the_python_unit_for_what_only_it_does(with_native, case):
    assert pick_estimator("auto", case, with_native) == "python"


def test_auto_without_a_native_build_takes_the_python_unit(tmp_path):
    assert pick_estimator("auto", CosimCase(), tmp_path) == "python"


@pytest.mark.parametrize("choice", ["native", "python"])
def test_an_explicit_choice_is_kept(tmp_path, with_native, choice):
    assert pick_estimator(choice, CosimCase(slices=1), tmp_path) == choice
