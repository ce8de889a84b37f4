"""The shipped precursor states (solver_fmu.shipped): used when the cache lacks the state and
the shipped file matches the requested config and solver version, ignored otherwise (computed).
The shipped model's own case is checked in tests/orchestration/test_precursor.py."""

import json

import numpy as np
import pytest

import solver_fmu.run as run
import solver_fmu.shipped as shipped
from solver_fmu.config import MotionConfig, SolverConfig
from solver_fmu.solver import Solver

TINY = SolverConfig(dx=0.04, domain=(-1.0, 2.0, -0.8, 0.8), crop=(-0.6, 1.8, -0.6, 0.6), dt=0.01,
                    motion=MotionConfig(kind="ramp", K=1.0, t_ramp=0.05), precursor_time=0.1, wake=None)


@pytest.fixture(scope="module")
def computed(tmp_path_factory):
    """The tiny case's precursor computed into a fresh cache, then shipped into another folder."""
    cache, ship_to = tmp_path_factory.mktemp("cache"), tmp_path_factory.mktemp("shipped")
    state = run.steady_state(TINY, cache=cache, dt=0.005)
    files = sorted(cache.glob("steady_*.npz"))
    assert len(files) == 2  # the precursor and its relaxation at Δt = 0.005
    for f in files:
        shipped.ship(f, ship_to)
    return state, ship_to


@pytest.fixture
def marches(monkeypatch):
    """Count the precursor marches (what a shipped state saves)."""
    calls = []
    real = run._march
    monkeypatch.setattr(run, "_march", lambda *a, **k: (calls.append(a[2]), real(*a, **k)))
    return calls


def test_a_matching_shipped_state_is_used_bit_for_bit(computed, tmp_path, monkeypatch, marches):
    state, folder = computed
    monkeypatch.setattr(shipped, "SHIPPED", folder)
    got = run.steady_state(TINY, cache=tmp_path, dt=0.005)  # empty cache
    assert marches == []
    for a, b in zip(got, state, strict=True):
        assert np.array_equal(a, b)


def _rewrite(path, **changes):
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    arrays.update(changes)
    np.savez_compressed(path, **arrays)


@pytest.mark.parametrize("tamper", ["config", "version"])
def test_a_shipped_state_of_another_config_or_version_is_ignored(computed, tmp_path, monkeypatch, marches, tamper):
    state, folder = computed
    local = tmp_path / "shipped"
    local.mkdir()
    for f in folder.glob("steady_*.npz"):
        (local / f.name).write_bytes(f.read_bytes())
        if tamper == "config":  # same file name (digest), but the stored config is another one
            cfg = json.loads(str(np.load(f)["config"]))
            cfg["reynolds"] = 200.0
            _rewrite(local / f.name, config=np.str_(json.dumps(cfg)))
        else:
            _rewrite(local / f.name, solver_version=np.str_("0.0.0-other"))
    monkeypatch.setattr(shipped, "SHIPPED", local)
    got = run.steady_state(TINY, cache=tmp_path / "cache", dt=0.005)
    assert len(marches) == 2  # both computed again ...
    for a, b in zip(got, state, strict=True):  # ... to the same state
        assert np.array_equal(a, b)


def test_another_case_does_not_find_a_shipped_state(computed, tmp_path, monkeypatch, marches):
    _, folder = computed
    monkeypatch.setattr(shipped, "SHIPPED", folder)
    run.steady_state(TINY.replace(reynolds=150.0), cache=tmp_path)
    assert len(marches) == 1


def test_precursor_ready_says_whether_the_start_marches(tmp_path, monkeypatch):
    monkeypatch.setattr(shipped, "SHIPPED", tmp_path / "none")
    solver = Solver(TINY)
    assert not run.precursor_ready(solver, cache=tmp_path)
    run.steady_state(TINY, cache=tmp_path, dt=solver.first_time_step())
    assert run.precursor_ready(solver, cache=tmp_path)
    assert run.precursor_ready(Solver(TINY.replace(start="rest")), cache=tmp_path / "empty")
