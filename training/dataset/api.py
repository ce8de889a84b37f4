"""Entry points of the dataset factory: :func:`generate`, :func:`info`, :func:`validate`
(``decompose`` lives in :mod:`training.dataset.decompose`)."""

from __future__ import annotations

import os
from pathlib import Path

from solver_fmu.config import SolverConfig

from .plan import Job, Plan, plan_from_preset
from .presets import Preset, get_preset
from .reader import GustDataset, load_dataset
from .runner import GenerationReport, Runner, run_plan


def solver_time_step(config: SolverConfig) -> float:
    """Δt_s the solver will use for ``config`` (its own rule)."""
    from solver_fmu.timestep import time_step

    return time_step(config)


def store_every_of(config: SolverConfig, dt: float) -> int:
    """Solver steps between snapshots (``store_interval`` wins over ``store_every``)."""
    if config.store_interval is not None:
        return max(1, int(round(config.store_interval / dt)))
    return config.store_every


def stored_duration(config: SolverConfig, n_snapshots: int) -> float | None:
    """The run length that stores ``n_snapshots`` snapshots (the first at t = 0) with the
    solver's own time-step rule, or None when the solver does not expose it."""
    dt = solver_time_step(config)
    if dt is None:
        return None
    steps = (n_snapshots - 1) * store_every_of(config, dt)
    return (steps + 0.5) * dt  # the solver marches floor(t_final/Δt) steps


def long_enough(plan: Plan) -> Plan:
    """Stretch ``t_final`` of every job whose Δt would store fewer than its ``max_snapshots``
    within ``t_final`` (the paper keeps the first 250 snapshots of every case, so slow cases run
    a little past 6 convective times; fast ones stop at 250 snapshots, before 6)."""
    jobs = []
    for j in plan.jobs:
        cfg = j.config
        if cfg.max_snapshots is not None:
            need = stored_duration(cfg, cfg.max_snapshots)
            if need is not None and need > cfg.t_final:
                cfg = cfg.replace(t_final=round(need, 6))
        jobs.append(Job(j.job_id, j.role, j.store, cfg, j.params, j.description))
    return Plan(plan.name, tuple(jobs), plan.split, plan.meta)


def align_ramp_references(plan: Plan) -> Plan:
    """Give each ramp-only reference its case's Δt_s and t_final, so that reference and case
    share one time grid snapshot for snapshot (the solver's Δt also depends on the gust, which
    the reference lacks)."""
    by_id = {j.job_id: j for j in plan.jobs}
    jobs = []
    for j in plan.jobs:
        case = by_id.get(j.params.get("case", "")) if j.job_id.startswith("ramp_only_") else None
        if case is not None:
            dt = solver_time_step(case.config)
            if dt is not None:
                j = Job(j.job_id, j.role, j.store,
                        j.config.replace(dt=dt, t_final=case.config.t_final), j.params,
                        j.description)
        jobs.append(j)
    return Plan(plan.name, tuple(jobs), plan.split, plan.meta)


def build_plan(preset: str | Preset, *, n_cases: int | None = None,
               seed: int | None = None, references: bool | None = None) -> Plan:
    """The preset's plan, with every run long enough for its snapshot count and each ramp-only
    reference (``references=True``, or the preset's ``ramp_references``) on its case's time grid."""
    plan = plan_from_preset(get_preset(preset, n_cases=n_cases, seed=seed, ramp_references=references))
    return align_ramp_references(long_enough(plan))


def precompute_steady_states(jobs: list[Job]) -> None:
    """Compute the solver's cached steady precursor once per distinct α₀/grid, here, before the
    workers start (otherwise every worker would compute the same one at the same time)."""
    from solver_fmu.run import precursor_config, steady_state

    seen = set()
    for j in jobs:
        if j.config.start != "steady":
            continue
        key = precursor_config(j.config).digest()
        if key not in seen:
            seen.add(key)
            steady_state(j.config)


def generate(preset: str | Preset = "paper", out: str | os.PathLike = "data/paper", *,
             workers: int | None = None, scheduler: str | None = None,
             n_cases: int | None = None, seed: int | None = None, limit: int | None = None,
             runner: Runner | None = None, progress: bool = True,
             retry_failed: bool = True, references: bool | None = None) -> GenerationReport:
    """Generate (or resume) a dataset. ``preset`` is ``paper``, ``fixed-alpha``, ``small`` or a
    :class:`Preset`; ``n_cases`` / ``seed`` override the preset's. ``workers`` (default: the
    CPU count) sizes the local process pool; ``scheduler`` ("tcp://host:8786") runs on an
    existing Dask cluster instead. ``references=True`` adds the ramp-only reference of every case
    (opt-in; the steady α = 0 reference is always there). ``runner`` replaces the flow solver (tests). The same command
    on the same folder resumes: finished runs are kept, unfinished and failed ones redone.
    Returns a report; check ``report.ok`` and print ``report.summary()``."""
    plan = build_plan(preset, n_cases=n_cases, seed=seed, references=references)
    prepare = precompute_steady_states if runner is None and scheduler is None else None
    return run_plan(plan, out, workers=workers, scheduler=scheduler, runner=runner,
                    progress=progress, retry_failed=retry_failed, limit=limit, prepare=prepare)


def validate(path: str | os.PathLike, deep: bool = True) -> GustDataset:
    """Full validation (index, every store, every value finite); raises a named error."""
    return load_dataset(path, deep=deep)


def info(path: str | os.PathLike) -> dict:
    """Summary of a dataset folder (works on an unfinished one too)."""
    return load_dataset(path, validate=False, allow_incomplete=True).summary()


def format_info(summary: dict) -> str:
    s = summary
    c = s["cases"]
    lines = [
        f"dataset {s['name']!r} at {s['path']} (plan {s['plan_digest']}, seed {s['seed']})",
        f"  cases: {c['done']}/{c['planned']} done, {c['failed']} failed, {c['pending']} pending;"
        f" references: {s['references']['done']}/{s['references']['planned']} done",
        "  split: " + ", ".join(f"{k} {v}" for k, v in s["split"].items()),
        f"  snapshots per case: {s['snapshots_per_case']}; grid: {s['grid']}; stored window "
        f"t ∈ [0, {s['time_window'][0] if s['time_window'] else '?'} … "
        f"{s['time_window'][1] if s['time_window'] else '?'}]",
        f"  size on disk: {s['bytes_on_disk'] / 1e6:.1f} MB"
        + (f" ({s['bytes_per_case'] / 1e6:.2f} MB per case)" if s["bytes_per_case"] else ""),
        f"  solver versions: {s['solver_versions']}",
        "  parameters covered (min … max of finished cases | preset range):",
    ]
    for name, p in s["parameters"].items():
        rng = p.get("range")
        rng_s = f" | [{rng[0]:g}, {rng[1]:g}]" if rng else ""
        lines.append(f"    {name:>9}: {p['min']:.4g} … {p['max']:.4g}{rng_s}")
    for jid, msg in s["failed"].items():
        lines.append(f"  FAILED {jid}: {msg}")
    return "\n".join(lines)


def dataset_size(path: str | os.PathLike) -> int:
    from .store import du

    return du(Path(path))
