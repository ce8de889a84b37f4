"""Running a case: the steady precursor (saved once, reused) and ``simulate``. Result files
(``save_result``, ``load_result``, ``to_xarray``) are :mod:`solver_fmu.io`'s."""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .config import MotionConfig, MotionKind, SolverConfig
from .errors import RestartFileError
from .files import atomic_path, cache_dir
from .shipped import load_shipped, read_state
from .solver import SimulationResult, Solver


# -- precursor ------------------------------------------------------------------------------
def precursor_config(cfg: SolverConfig) -> SolverConfig:
    """The fixed body at α₀ in undisturbed flow, started from rest."""
    m = cfg.motion
    return cfg.replace(
        motion=MotionConfig(kind=MotionKind.FIXED, alpha0=m.alpha0, pivot=m.pivot),
        gust=None,
        start="rest",
        t_final=cfg.precursor_time,
        dt=None,
        max_snapshots=None,
        sensors=None,
        store_every=1,  # recording options do not change the flow: one precursor serves all
        store_interval=None,
    )


def _precursor_key(pre: SolverConfig) -> str:
    return hashlib.sha256(pre.identity_json().encode()).hexdigest()[:20]


#: Convective times the steady precursor is relaxed at a case's own Δt before t = 0 (the loads of
#: a fixed NACA 0012 settle within 0.6 units after a change of Δt: docs/timestep.md).
RELAX_TIME = 0.6


def _load_state(path: Path, expected: SolverConfig) -> tuple[np.ndarray, np.ndarray, dict | None] | None:
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            if SolverConfig.from_dict(json.loads(str(data["config"]))) != expected:
                raise RestartFileError(f"{path}: stored config does not match the requested precursor")
            return read_state(data)
    except (OSError, KeyError, ValueError) as err:
        raise RestartFileError(f"saved precursor state {path} is unreadable ({err}); delete it to recompute") from err


def _save_state(path: Path, solver: Solver, config: SolverConfig) -> None:
    extra = {f"wake_{k}": v for k, v in solver.wake.state().items()} if solver.wake is not None else {}
    with atomic_path(path) as tmp:
        np.savez(tmp, omega=solver.omega, force=solver.force_points, config=config.to_json(), **extra)


def _solver_state(solver: Solver) -> tuple[np.ndarray, np.ndarray, dict | None]:
    return solver.omega.copy(), solver.force_points.copy(), None if solver.wake is None else solver.wake.state()


def steady_state(cfg: SolverConfig, progress: bool = False, cache: Path | None = None,
                 dt: float | None = None, wake: bool = False) -> tuple:
    """(vorticity, surface point forces) of the steady flow at α₀, from the cache or a precursor
    run from rest of ``precursor_time`` convective times; with ``dt``, then relaxed for
    :data:`RELAX_TIME` at that Δt (the case's first step), so that a case started from it is
    steady from its first snapshot (cached per Δt). ``wake``: the far wake's blobs as a third
    item (None without a wake buffer), for ``Solver.set_state(*state)``. A state missing from the
    cache is taken from the package's shipped ones when one matches (:mod:`solver_fmu.shipped`)."""
    pre = precursor_config(cfg)
    folder = Path(cache) if cache is not None else cache_dir() / "precursor"
    path = folder / f"steady_{_precursor_key(pre)}.npz"
    state = _load_state(path, pre) or load_shipped(path.name, pre)
    if state is None:
        solver = Solver(pre)
        _march(solver, pre.t_final, progress, "precursor (steady α₀)")
        _save_state(path, solver, pre)
        state = _solver_state(solver)
    if dt is not None:
        relax = pre.replace(dt=dt, t_final=RELAX_TIME)
        path = folder / f"steady_{_precursor_key(relax)}.npz"
        relaxed = _load_state(path, relax) or load_shipped(path.name, relax)
        if relaxed is None:
            solver = Solver(relax)
            solver.set_state(*state)
            _march(solver, RELAX_TIME, progress, f"precursor relaxed at Δt = {dt:.4g}")
            _save_state(path, solver, relax)
            relaxed = _solver_state(solver)
        state = relaxed
    return state if wake else state[:2]


def precursor_ready(solver: Solver, cache: Path | None = None) -> bool:
    """Whether :func:`start_state` finds the steady precursor of ``solver`` and its relaxation at
    the solver's first Δt in the cache or among the shipped states, so that it marches nothing
    (always true for a start from rest)."""
    cfg = solver.config
    if cfg.start != "steady":
        return True
    folder = Path(cache) if cache is not None else cache_dir() / "precursor"
    pre = precursor_config(cfg)
    for c in (pre, pre.replace(dt=solver.first_time_step(), t_final=RELAX_TIME)):
        name = f"steady_{_precursor_key(c)}.npz"
        if not (folder / name).exists() and load_shipped(name, c) is None:
            return False
    return True


def _march(solver: Solver, t_final: float, progress: bool, label: str, on_store: Callable | None = None,
           store_every: int = 1, max_store: int | None = None) -> None:
    """March to ``t_final`` on the solver's storage grid, calling ``on_store`` at t = 0 and after
    every ``store_every`` intervals (at most ``max_store`` times)."""
    T = solver.interval * store_every  # between stores
    n_intervals = int(math.floor(t_final / T + 1e-9))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_intervals, desc=label, unit="interval", leave=False)
    stored = 0
    if on_store is not None:
        on_store(solver)
        stored = 1
    try:
        for n in range(1, n_intervals + 1):
            solver.advance(n * T)  # lands on nT exactly (and checks the health)
            if bar is not None:
                bar.update(1)
            if on_store is not None:
                on_store(solver)
                stored += 1
                if max_store is not None and stored >= max_store:
                    break
    finally:
        if bar is not None:
            bar.close()


def _run_lengths(ks: list[int]) -> list[list[int]]:
    """[[k, number of consecutive intervals], …]."""
    out: list[list[int]] = []
    for k in ks:
        if out and out[-1][0] == k:
            out[-1][1] += 1
        else:
            out.append([k, 1])
    return out


def start_state(solver: Solver, progress: bool = False) -> Solver:
    """Put a fresh solver in its initial state: for ``start="steady"`` the precursor's steady flow,
    relaxed at the solver's first Δt (so the case is steady from its first snapshot); a start from
    rest keeps the zero vorticity. Shared by :func:`simulate` and the solver FMU."""
    cfg = solver.config
    if cfg.start == "steady":
        solver.set_state(*steady_state(cfg, progress=progress, wake=True))
        solver.set_state(*steady_state(cfg, progress=progress, dt=solver.first_time_step(), wake=True))
    return solver


def simulate(config: SolverConfig, progress: bool = False,
             alpha_fn: Callable[[float], float] | None = None) -> SimulationResult:
    """Run one case and return its recorded snapshots: the initial state, then every
    ``store_interval`` exactly (or every ``store_every`` steps without one), at most
    ``max_snapshots``. A case started "steady" starts from the precursor relaxed at its first Δt."""
    t_start = time.perf_counter()
    solver = Solver(config, alpha_fn=alpha_fn)
    t_setup = time.perf_counter()
    start_state(solver, progress)
    t_pre = time.perf_counter()
    rec: dict[str, list] = {k: [] for k in ("t", "alpha", "alpha_dot", "cl", "cd", "cp", "vorticity")}

    def store(s: Solver) -> None:
        d = s.diagnostics()
        rec["t"].append(d.t)
        rec["alpha"].append(d.alpha)
        rec["alpha_dot"].append(d.alpha_dot)
        rec["cl"].append(d.cl)
        rec["cd"].append(d.cd)
        rec["cp"].append(d.cp)
        rec["vorticity"].append(d.vorticity.astype(np.float32))

    every = 1 if config.store_interval is not None else config.store_every
    _march(solver, config.t_final, progress, "simulate", store, every, config.max_snapshots)
    t_end = time.perf_counter()
    dts = [solver.interval / k for k in solver.k_history] or [solver.dt]
    return SimulationResult(
        config=config,
        t=np.asarray(rec["t"]),
        alpha=np.asarray(rec["alpha"]),
        alpha_dot=np.asarray(rec["alpha_dot"]),
        cl=np.asarray(rec["cl"]),
        cd=np.asarray(rec["cd"]),
        cp=np.asarray(rec["cp"]),
        vorticity=np.asarray(rec["vorticity"]),
        crop_x=solver.crop_x,
        crop_y=solver.crop_y,
        sensor_fractions=solver.sensor_fractions,
        dt_solver=min(dts),  # the smallest step taken (adaptive runs: timings["dt_max"], ["k_history"])
        dt_store=solver.interval * every,
        timings={"precursor_s": t_pre - t_setup, "setup_s": t_setup - t_start, "march_s": t_end - t_pre,
                 "steps": solver.step_index, "schur_builds": solver.schur_builds,
                 "max_cfl": solver.max_cfl, "dt_max": max(dts),
                 "k_history": _run_lengths(solver.k_history) if config.store_interval is not None else [],
                 "interval": solver.interval},
    )

