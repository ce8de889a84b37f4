"""Response decomposition of paper §3.1.1 / MISSION §5.1: gust only (airfoil fixed at α = 0),
ramp only (no gust), and both combined, for t_ramp = 1, K = 0.125, D_y = −1.92, σ = 0.15,
y₀ = −0.12, t₀ = 1.0; with a figure like the paper's Fig. 4 (loads, α, Cp at sensor 5, rows of
vorticity snapshots).

The three runs form a small plan run by the same machinery as the datasets (parallel,
resumable); the output folder is a dataset that :func:`load_dataset` opens.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from solver_fmu.cases import DECOMPOSITION, DECOMPOSITION_INSTANTS, FIG4, decomposition
from solver_fmu.motion import pose

from .plan import Job, Plan, Role
from .reader import load_dataset
from .runner import GenerationReport, Runner, run_plan
from .store import STORE_SUFFIX

#: MISSION §5.1 (paper Fig. 4): the parameters of the named case ``solver_fmu.cases.FIG4``.
DECOMPOSITION_CASE = dict(FIG4.params)
#: The runs (``solver_fmu.cases.DECOMPOSITION``: the one definition, shared with the experiment).
COMPONENTS = tuple(DECOMPOSITION)
SENSOR = 5  # paper numbering; index 4
#: The vorticity rows of the figure: the paper's instants t₁…t₄.
SNAPSHOT_TIMES = DECOMPOSITION_INSTANTS


def decomposition_plan(dx: float = 0.02, t_final: float = 6.0, n_snapshots: int | None = None,
                       precursor_time: float = 20.0, **solver_options: object) -> Plan:
    p = DECOMPOSITION_CASE
    kw = dict(dx=dx, t_final=t_final, max_snapshots=n_snapshots, start="steady", precursor_time=precursor_time,
              **solver_options)
    jobs = tuple(Job(name, Role.CASE, f"cases/{name}{STORE_SUFFIX}", c, dict(p), DECOMPOSITION[name])
                 for name, c in decomposition(**kw).items())
    meta = {"kind": "decomposition", "case": dict(p), "dx": dx, "t_final": t_final,
            "n_snapshots": n_snapshots, "solver_options": dict(solver_options)}
    return Plan("decomposition", jobs, None, meta)


@dataclass
class DecompositionReport:
    generation: GenerationReport
    figure: Path | None


def decompose(out: str | Path, *, dx: float = 0.02, t_final: float = 6.0,
              workers: int | None = None, scheduler: str | None = None,
              runner: Runner | None = None, progress: bool = True, figure: bool = True,
              precursor_time: float = 20.0, **solver_options: object) -> DecompositionReport:
    """Run (or resume) the three runs into ``out`` and write ``out/decomposition.png``."""
    plan = decomposition_plan(dx=dx, t_final=t_final, precursor_time=precursor_time,
                              **solver_options)
    gen = run_plan(plan, out, workers=workers, scheduler=scheduler, runner=runner,
                   progress=progress)
    fig_path = None
    if figure and gen.ok:
        fig_path = plot_decomposition(out, Path(out) / "decomposition.png")
    return DecompositionReport(gen, fig_path)


def _outline_at(case, alpha: float) -> np.ndarray:
    """The stored body outline of ``case`` at angle ``alpha`` (the solver's pose rule)."""
    ref = np.stack([case.outline_x.values, case.outline_y.values], axis=1)
    return pose(ref, np.asarray(case.attrs["body_pivot"], float), alpha, 0.0)[0]


def plot_decomposition(path: str | Path, figure: str | Path) -> Path:
    """Figure from a finished decomposition folder: α, C_L, C_D, Cp at sensor 5 of the three
    runs, and one row of vorticity snapshots per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ds = load_dataset(path)
    runs = {name: ds.case(name).load() for name in COMPONENTS}
    colors = {"gust_only": "tab:blue", "ramp_only": "tab:orange", "combined": "tab:purple"}
    t_max = min(float(r.time[-1]) for r in runs.values())
    times = [t for t in SNAPSHOT_TIMES if t <= t_max] or [t_max]
    fig = plt.figure(figsize=(3.0 * len(times), 4.5 + 1.6 * len(runs)), layout="constrained")
    grid = fig.add_gridspec(2, 1, height_ratios=[2.6, 1.6 * len(runs) / 2.0])
    top = grid[0].subgridspec(2, 2)
    panels = [("alpha", "α [deg]", np.degrees), ("cl", "$C_L$", None), ("cd", "$C_D$", None),
              ("cp", f"$C_p$ (sensor {SENSOR})", None)]
    for k, (var, label, fn) in enumerate(panels):
        ax = fig.add_subplot(top[k // 2, k % 2])
        for name, r in runs.items():
            y = r[var].isel(sensor=SENSOR - 1) if var == "cp" else r[var]
            y = fn(y) if fn else y
            ax.plot(r.time, y, color=colors[name], label=name.replace("_", " "))
        ax.set_ylabel(label)
        ax.set_xlabel("t U/c")
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=8)
    rows = grid[1].subgridspec(len(runs), len(times))
    vmax = 0.5 * max(float(np.abs(r.vorticity).max()) for r in runs.values()) or 1.0
    levels = np.linspace(-vmax, vmax, 41)
    for i, (name, r) in enumerate(runs.items()):
        for j, t in enumerate(times):
            ax = fig.add_subplot(rows[i, j])
            snap = r.sel(time=t, method="nearest")
            ax.contourf(r.x, r.y, np.clip(snap.vorticity, -vmax, vmax), levels=levels,
                        cmap="RdBu_r", extend="both")
            ax.fill(*_outline_at(r, float(snap.alpha)).T, color="0.3")
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(f"t = {float(snap.time):.2f}", fontsize=9)
            if j == 0:
                ax.set_ylabel(name.replace("_", " "), fontsize=9)
    p = DECOMPOSITION_CASE
    fig.suptitle(f"Response decomposition: K = {p['K']}, D_y = {p['Dy']}, σ = {p['sigma']}, "
                 f"y₀ = {p['y0']}, t₀ = {p['t0']}, t_ramp = {p['t_ramp']}", fontsize=10)
    figure = Path(figure)
    figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    return figure
