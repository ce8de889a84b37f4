"""The solver core (issue 29): a flow state, a step built once per Δt, a Δt policy object and
diagnostics that are functions of the state; no back-compat shims, no import circle."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from solver_fmu import diagnostics
from solver_fmu.assembly import Assembly, make_step
from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
from solver_fmu.state import FlowState
from solver_fmu.timestep import FixedSteps, TimeStepLadder, step_policy

SRC = Path(__file__).resolve().parents[2] / "solver_fmu"
SMALL = dict(dx=0.04, domain=(-1.2, 2.4, -0.9, 0.9), crop=(-1.0, 2.2, -0.7, 0.7), start="rest", wake=None)


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The solver_fmu modules ``path`` imports anywhere (a lazy import inside a function too);
    ``from . import x`` counts as module x when there is one, else as the package's __init__."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.level == 1 or (node.module or "").startswith("solver_fmu")):
            base = (node.module or "").removeprefix("solver_fmu").lstrip(".") if node.level == 0 else node.module
            if base:
                out.add(base.split(".")[0])
            else:
                out |= {a.name if a.name in modules else "__init__" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("solver_fmu.")}
    return out


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every cycle of a dependency graph found by depth-first search (each once per start)."""
    cycles, done = [], set()

    def visit(node, path):
        if node in path:
            cycles.append(path[path.index(node):] + [node])
            return
        if node in done:
            return
        for nxt in sorted(graph.get(node, ())):
            visit(nxt, path + [node])
        done.add(node)

    for n in sorted(graph):
        visit(n, [])
    return cycles


def test_the_solver_package_has_no_import_circle_and_no_shims():
    """Module by module (the package's __init__, its facade, left out), lazy imports included."""
    files = {p.stem: p for p in SRC.glob("*.py") if p.stem != "__init__"}
    graph = {m: _imports(p, set(files)) - {"__init__", m} for m, p in files.items()}
    assert graph["solver"] >= {"assembly", "diagnostics", "state", "timestep"} and "run" not in graph["solver"]
    assert import_cycles(graph) == []
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c", "a"]]
    import solver_fmu.run as run
    import solver_fmu.solver as solver

    assert not hasattr(solver, "__getattr__") and not hasattr(solver, "simulate")
    assert not hasattr(run, "load_result") and not hasattr(run, "save_result") and not hasattr(run, "to_xarray")


def test_diagnostics_reach_no_private_attribute():
    """diagnostics.py reads the assembly, the step and the state through public names only."""
    tree = ast.parse((SRC / "diagnostics.py").read_text())
    private = sorted({n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
                      and n.attr.startswith("_") and not n.attr.startswith("__")})
    assert private == []
    assert "Solver" not in {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}


def test_a_step_is_a_function_of_the_state():
    """The same state stepped twice gives the same state, the input untouched; stepping by hand
    with make_step is what Solver.advance does."""
    from solver_fmu.solver import Solver

    cfg = SolverConfig(**SMALL, motion=MotionConfig(K=1.0, t_ramp=0.0), dt=0.01, t_final=0.05,
                       gust=GustConfig(Dy=-1.0, sigma_x=0.15, sigma_y=0.15, x0=-0.6, t0=0.02))
    asm = Assembly(cfg)
    step = make_step(asm, cfg.dt)
    omega = np.zeros((asm.grid.nx, asm.grid.ny))
    s0 = FlowState(0.0, omega, asm.streamfunction(omega), np.zeros((asm.body.n, 2)))
    a, b = step(s0, 0.01, 1, 0), step(s0, 0.01, 1, 0)
    assert s0.t == 0.0 and s0.step_index == 0 and not s0.omega.any() and s0.force_sample is None
    assert a.t == 0.01 and a.step_index == 1 and a.force_sample[0] == pytest.approx(0.005)
    np.testing.assert_array_equal(a.omega, b.omega)
    np.testing.assert_array_equal(a.force_points, b.force_points)
    state = s0
    for i in range(1, 4):
        state = step(state, i * 0.01, i, 0)
    solver = Solver(cfg)
    solver.advance(0.03)
    np.testing.assert_allclose(solver.omega, state.omega, rtol=0, atol=1e-12 * np.abs(state.omega).max())
    cl, cd = diagnostics.coefficients(asm, state)
    assert (cl, cd) == pytest.approx(solver.coefficients(), rel=1e-10)
    np.testing.assert_allclose(diagnostics.surface_pressure(asm, step, state), solver.surface_pressure(),
                               rtol=1e-9, atol=1e-12)


def test_the_time_step_policy_is_chosen_by_the_config():
    ladder = step_policy(SolverConfig(**SMALL), 0.8, lambda t: 0.0)
    assert isinstance(ladder, TimeStepLadder) and ladder.adaptive and ladder.interval == 0.024
    assert ladder.choose(0.0, lambda: 1.0) == ladder.k(0.0, 1.0)
    fixed = step_policy(SolverConfig(**SMALL, dt=0.004), 0.8, lambda t: 0.0)  # no grid: T = Δt, k = 1
    assert isinstance(fixed, FixedSteps) and not fixed.adaptive and (fixed.interval, fixed.k0) == (0.004, 1)
    on_grid = step_policy(SolverConfig(**SMALL, dt=0.004, store_interval=0.024), 0.8, lambda t: 0.0)
    assert (on_grid.interval, on_grid.k0) == (0.024, 6)
    assert on_grid.choose(0.0, lambda: pytest.fail("a fixed step measures no flow speed")) == 6
