"""The flow state: what one step takes and gives (:func:`solver_fmu.assembly.make_step`).

Units: chords c, times c/U∞. The grid fields are on the nodes of the full grid (nx, ny).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FlowState:
    """The vorticity ω and its streamfunction ψ at time ``t``, the surface point forces on the
    fluid at ``t`` (N, 2), and the step's own force sample (t + Δt/2, F̄) the next step
    extrapolates from (None: none yet; docs/timestep.md). ``n``/``j``: the position on the
    storage grid, t = nT + jT/k (step j of interval n). The far wake's blobs are kept by the
    assembly's :class:`~solver_fmu.wake.WakeBuffer`, which the step advances in place."""

    t: float
    omega: np.ndarray
    psi: np.ndarray
    force_points: np.ndarray
    force_sample: tuple[float, np.ndarray] | None = None
    step_index: int = 0
    n: int = 0
    j: int = 0
