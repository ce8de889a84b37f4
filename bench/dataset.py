"""Dataset-factory benchmark: cases per hour at ``--preset paper`` with the default workers, and
size on disk per case. ``run() -> dict`` (called by ``bench/run.py``).

Measured on shortened runs of the paper preset's own cases through the real factory (process
pool with the default workers, Zarr writing), then extrapolated per case of the full plan:

1. The steady precursor (one per dataset, cached by the solver) is timed on its own
   (``precursor_s``) and not counted per case.
2. Round F1 / F2: the first ``workers`` cases, truncated to ``SHORT`` and ``2·SHORT`` stored
   snapshots (the body is still fixed then: the ramp starts at t = 1). Wall = a + c_f·steps
   gives the fixed overhead a (worker start, set-up, writing) and the cost c_f per fixed-body
   step. Round M: the same cases with the ramp moved to t = 0.05, ``SHORT`` snapshots, so the
   body moves throughout: c_m per moving-body step (Schur complements rebuilt).
3. Each job of the full plan (100 cases + 101 references) then costs
   a + c_f·N_fixed + c_m·N_moving with its own Δt and its own ramp window
   [t_ramp − 3/a_s, t_ramp + Δα/α̇₀ + 3/a_s] inside its 250-snapshot window. cases/hour =
   100 / (Σ job cost / workers) — reported for the cases alone and including the references.
4. Size on disk per case = bytes per snapshot of the F2 stores · 250 (vorticity dominates; later,
   gustier snapshots compress a little worse, so this is a lower estimate).
"""

from __future__ import annotations

import dataclasses
import shutil
import tempfile
import time
from pathlib import Path

SHORT = 10  # stored snapshots of the short rounds (30 solver steps)


def _truncated(plan, n_snap: int, ids: list[str], t_ramp: float | None = None):
    from training.dataset.plan import Job, Plan

    jobs = []
    for j in plan.jobs:
        if j.job_id in ids:
            cfg = j.config.replace(max_snapshots=n_snap)
            if t_ramp is not None:
                cfg = cfg.replace(motion=dataclasses.replace(cfg.motion, t_ramp=t_ramp))
            jobs.append(Job(j.job_id, j.role, j.store, cfg, j.params, j.description))
    return Plan(f"bench-{n_snap}-{t_ramp}", tuple(jobs), None, {"kind": "bench"})


def _steps(cfg, dt: float) -> tuple[float, float]:
    """(fixed-body steps, moving-body steps) of one full job."""
    from training.dataset.api import store_every_of

    n = (cfg.max_snapshots - 1) * store_every_of(cfg, dt)
    t_end = n * dt
    m = cfg.motion
    if m.kind.value != "ramp":
        return float(n), 0.0
    t0 = m.t_ramp - 3.0 / m.a_s
    t1 = m.t_ramp + abs(m.delta_alpha) / (2.0 * m.K) + 3.0 / m.a_s
    moving = max(0.0, min(t1, t_end) - max(t0, 0.0)) / dt
    return n - moving, moving


def run() -> dict:
    from training.dataset.api import build_plan, precompute_steady_states, solver_time_step
    from training.dataset.runner import default_workers, run_plan
    from training.dataset.store import du

    workers = default_workers()
    plan = build_plan("paper")
    n_full = plan.jobs[0].config.max_snapshots
    ids = plan.case_ids[:workers]
    from training.dataset.api import store_every_of

    # steps per stored snapshot differ per case (fixed cadence, per-case Δt): the rounds run the
    # measured cases side by side, so their mean stands for a round's step count
    store_every = sum(store_every_of(plan.job(i).config, solver_time_step(plan.job(i).config)) for i in ids) / len(ids)
    t0 = time.perf_counter()
    precompute_steady_states([plan.jobs[0]])
    precursor_s = time.perf_counter() - t0
    tmp = Path(tempfile.mkdtemp(prefix="bench-dataset-"))
    try:
        walls, size_f2 = {}, 0.0
        for name, n, t_ramp in (("F1", SHORT, None), ("F2", 2 * SHORT, None),
                                ("M", SHORT, 0.05)):
            sub = _truncated(plan, n, ids, t_ramp)
            rep = run_plan(sub, tmp / name, workers=workers, progress=False)
            if not rep.ok:
                return {"error": rep.summary()}
            walls[name] = rep.elapsed_s
            if name == "F2":
                size_f2 = sum(du(tmp / name / j.store) for j in sub.jobs) / len(sub.jobs)
        steps = SHORT * store_every
        c_f = (walls["F2"] - walls["F1"]) / steps  # wall s per step of a round of `workers`
        a = walls["F1"] - c_f * steps
        c_m = (walls["M"] - a) / steps
        cost = {}
        for j in plan.jobs:
            n_f, n_m = _steps(j.config, solver_time_step(j.config))
            cost[j.job_id] = a + c_f * n_f + c_m * n_m
        case_s = sum(v for k, v in cost.items() if k in set(plan.case_ids))
        all_s = sum(cost.values())
        n_cases = len(plan.case_ids)
        bytes_per_snapshot = size_f2 / (2 * SHORT)
        return {
            "device": "CPU", "workers": workers,
            "cases_measured": ids,
            "wall_s": {k: round(v, 2) for k, v in walls.items()},
            "fit": {"a_s": round(a, 2), "c_fixed_s_per_step": round(c_f, 4),
                    "c_moving_s_per_step": round(c_m, 4)},
            "mean_s_per_case": round(case_s / n_cases, 1),
            "cases_per_hour": round(n_cases * 3600 / (case_s / workers), 2),
            "cases_per_hour_with_references": round(n_cases * 3600 / (all_s / workers), 2),
            "paper_dataset_hours": round(all_s / workers / 3600, 2),
            "precursor_s": round(precursor_s, 2),
            "mb_per_case_estimate": round(bytes_per_snapshot * n_full / 1e6, 2),
            "raw_mb_per_case_float32": round(n_full * (120 * 240 + 11 + 4) * 4 / 1e6, 2),
            "how": "rounds F1, F2 (fixed body) and M (moving body) of truncated paper cases; "
                   "per-job cost a + c_f·N_fixed + c_m·N_moving summed over the full plan",
        }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
