"""Shared fixtures: the two FMUs built once per session (into a temporary folder), the fixture
model, and the solver parameters of its grid (the ``small`` preset: Δx 0.024)."""

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

MODEL = ROOT / "tests" / "fixtures" / "model-tiny"


@pytest.fixture(scope="session")
def model_path() -> Path:
    if not (MODEL / "card.json").is_file():
        pytest.fail(f"fixture model {MODEL} is missing (training.fixture.make_fixture_model writes it)")
    return MODEL


@pytest.fixture(scope="session")
def fmus(tmp_path_factory) -> dict[str, Path]:
    """The FMUs built from this checkout (the estimator without a bundled model), in one folder."""
    from orchestration.fmubuild.build import ESTIMATOR, SOLVER, build_fmu
    from orchestration.sensor_fmu.build import build_sensor_fmu

    out = tmp_path_factory.mktemp("fmus")
    return {"solver": build_fmu(SOLVER, out), "estimator": build_fmu(ESTIMATOR, out), "sensor": build_sensor_fmu(out)}


@pytest.fixture(scope="session")
def grid_params(model_path) -> dict:
    """Solver FMU parameters for the fixture's grid, started from rest (no precursor), 4
    substeps per communication step (Δt = 0.006: CFL ≈ 0.25 before the gust)."""
    from solver_fmu.config import wake_parameter

    card = json.loads((model_path / "card.json").read_text())
    g = card["grid"]
    p = {"reynolds": g["reynolds"], "dx": g["dx"], "start": "rest", "substeps": 4,
         "communication_step": card["forecast"]["dt"], "wake": wake_parameter(g.get("wake"))}
    p.update({f"domain[{i + 1}]": v for i, v in enumerate(g["domain"])})
    p.update({f"crop[{i + 1}]": v for i, v in enumerate(g["crop"])})
    return p


@pytest.fixture(scope="session")
def bundled_estimator(tmp_path_factory, model_path) -> Path:
    """The estimator FMU with the fixture model bundled (tools that cannot set ``model_path``)."""
    from orchestration.fmubuild.build import ESTIMATOR, build_fmu

    return build_fmu(ESTIMATOR, tmp_path_factory.mktemp("bundled"), model_path)
