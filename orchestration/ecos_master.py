"""The solver + estimator pair under a third FMI importer: Ecos (``ecospy``; libcosim's authors'
successor engine, C++, bundled in the wheel). Like libcosim (:mod:`.libcosim_master`) its fixed-step
algorithm steps every unit from the previous point's values and transfers afterwards (Jacobi: the
estimator at cycle k sees the solver's Cp of t_{k−1}). Direct connections, no sensor model. Test
and comparison use only."""

from __future__ import annotations

import numpy as np

N_SENSORS = 11


def run_pair(solver_fmu: str, estimator_fmu: str, solver_params: dict, estimator_params: dict, h: float,
             n_steps: int, outputs: dict[str, list[str]]) -> dict[str, np.ndarray]:
    """Connect solver Cp[i] → estimator Cp[i], step ``n_steps`` times at ``h``; returns the
    ``outputs`` ({"solver": [...], "estimator": [...]}) after each step, shape (n_steps, len)."""
    from ecospy import EcosSimulation, EcosSimulationStructure

    structure = EcosSimulationStructure()
    structure.add_model("solver", str(solver_fmu))
    structure.add_model("estimator", str(estimator_fmu))
    params = {f"solver::{k}": v for k, v in solver_params.items()}
    params.update({f"estimator::{k}": v for k, v in estimator_params.items()})
    # ecospy types the values by their Python type: an integral Real must be a float
    structure.add_parameter_set("case", {k: float(v) if isinstance(v, int) and not isinstance(v, bool)
                                         and k in _reals(solver_fmu, estimator_fmu) else v for k, v in params.items()})
    for i in range(1, N_SENSORS + 1):
        structure.make_real_connection(f"solver::Cp[{i}]", f"estimator::Cp[{i}]")
    sim = EcosSimulation(structure=structure, step_size=h)
    try:
        if not sim.init(parameter_set="case"):
            raise RuntimeError("ecos: initialisation failed (see the FMU log above)")
        rows = {unit: [] for unit in outputs}
        for _ in range(n_steps):
            sim.step()
            for unit, names in outputs.items():
                rows[unit].append([sim.get_real(f"{unit}::{n}") for n in names])
        sim.terminate()
    finally:
        sim.free()
    return {unit: np.asarray(v, float) for unit, v in rows.items()}


def _reals(*fmus) -> set[str]:
    from fmpy import read_model_description

    out = set()
    for unit, path in zip(("solver", "estimator"), fmus, strict=True):
        out |= {f"{unit}::{v.name}" for v in read_model_description(str(path)).modelVariables if v.type == "Real"}
    return out
