"""The optional vorticity-slice channel: which slices, the check before stepping, the variable names.

The slice positions are the solver FMU's constants ``slice_x[1..3]`` (``solver_fmu.cases.SLICE_X``,
the paper's x = −0.3, 0.5, 1.1), read from its model description, so the master imports neither
package. A choice is a count k (the first k of them: 1 = x −0.3, 3 = all three) or explicit x
positions (each must be one of the solver's). The estimator FMU gets them as its ``slices``
parameter (a JSON list); before stepping, :func:`check_slices` compares what the estimator
assimilates with what the solver outputs (the x, and the crop column each side reads) and raises
:class:`SliceMismatchError` naming every difference. Slice j of the estimator reads
``omega_slice[j,i]``, fed from the solver's ``omega_slice[m,i]`` (m its matching slice),
rows i = 1 … crop_ny.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from latentgust_contract.case import slice_choice  # noqa: F401 — re-exported
from latentgust_contract.signals import N_SLICES

from .errors import SliceMismatchError

#: the estimator FMU's declared slice inputs (``omega_slice[1..3, *]``); the case's slice choice
#: (:func:`slice_choice`) is the contract's
N_SLICES_MAX = N_SLICES


def solver_slice_x(solver_fmu: str | Path) -> tuple[float, ...]:
    """The solver FMU's slice positions: its constants ``slice_x[j]`` (model description)."""
    from .fmi import model_description

    if not Path(solver_fmu).is_file():
        raise FileNotFoundError(f"FMU {solver_fmu} does not exist (build it with `make fmus`)")
    md = model_description(solver_fmu)
    found = {}
    for v in md.modelVariables:
        if v.name.startswith("slice_x[") and v.variability == "constant":
            found[int(v.name[len("slice_x["):-1])] = float(v.start)
    if not found:
        raise SliceMismatchError([f"{Path(solver_fmu).name} declares no slice_x constants (built before the "
                                  "slice outputs existed: rebuild it with `make fmus`)"])
    return tuple(found[j] for j in sorted(found))


def resolve(choice: int | tuple[float, ...], available: Sequence[float]) -> tuple[float, ...]:
    """The x positions a (normalised) choice means, given the solver's slice positions."""
    if isinstance(choice, int):
        if choice > len(available):
            raise SliceMismatchError([f"{choice} slices asked, the solver FMU has {len(available)}"])
        return tuple(float(v) for v in available[:choice])
    return tuple(choice)


def estimator_parameter(xs: Sequence[float]) -> str:
    """The estimator FMU's ``slices`` parameter for these x."""
    return json.dumps([float(v) for v in xs]) if len(xs) else "none"


def check_slices(solver, estimator, tol_x: float = 1e-12, tol_node: float = 1e-9) -> list[int]:
    """For every slice j the (initialised) estimator assimilates, the solver slice m (1-based) at
    the same x, after checking that the solver outputs it (``slices_enabled``) and that both read
    the same crop column (``slice_node_x``). Raises :class:`SliceMismatchError` listing all."""
    k = int(estimator.integer(["n_slices"])[0])
    if k == 0:
        return []
    est_x = estimator.real([f"slice_x[{j}]" for j in range(1, k + 1)])
    est_node = estimator.real([f"slice_node_x[{j}]" for j in range(1, k + 1)])
    n = len([name for name in solver.vars if name.startswith("slice_x[")])
    sol_x = solver.real([f"slice_x[{m}]" for m in range(1, n + 1)])
    sol_node = solver.real([f"slice_node_x[{m}]" for m in range(1, n + 1)])
    bad, match = [], []
    for j in range(k):
        hits = np.flatnonzero(np.abs(sol_x - est_x[j]) <= tol_x)
        if hits.size == 0:
            bad.append(f"estimator slice {j + 1} at x = {est_x[j]:g} is not a solver slice "
                       f"(solver slice_x {sol_x.tolist()})")
            continue
        m = int(hits[0])
        if not np.isfinite(sol_node[m]):
            bad.append(f"solver slice {m + 1} (x = {sol_x[m]:g}) is not output (solver slices_enabled is false)")
        elif abs(sol_node[m] - est_node[j]) > tol_node:
            bad.append(f"slice x = {est_x[j]:g}: the solver reads the crop column at x = {float(sol_node[m])!r}, the "
                       f"estimator the card's column at x = {float(est_node[j])!r}")
        match.append(m + 1)
    if bad:
        raise SliceMismatchError(bad)
    return match


def variable_names(slices: Sequence[int], ny: int) -> list[str]:
    """``omega_slice[j,i]`` for the given 1-based slices j, rows i = 1 … ny (slice-major)."""
    return [f"omega_slice[{j},{i}]" for j in slices for i in range(1, ny + 1)]
