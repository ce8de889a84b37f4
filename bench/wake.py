"""Issue 17 §1: how the outflow edge of the vorticity domain changes the loads (docs/journal/2026-12-15-wake.md).

    python -m bench.wake run --case pitch --option default [--out /work/data/ref17]
    python -m bench.wake compare --out /work/data/ref17
    python -m bench.wake cost [--steps 40 --repeats 3]
    python -m bench.wake store-ref [--out /work/data/ref17]

``run``: one case (``pitch``: the K = 0.4 pitch-up without gust; ``fig4``: ``solver_fmu.cases.FIG4``)
on one domain option of :data:`OPTIONS`, saved as ``<case>_<option>.nc``. ``compare``: the RMS
errors of C_L, C_D and every sensor's Cp over t ∈ [0, 6] relative to the largest magnitude of the
reference run (``ref``), and the steady C_D at α = 0 (the first snapshot: the precursor). ``cost``:
ms per solver step of each option at the same Δt, side by side in one process, repeated.
``store-ref``: the reference runs' loads (t, C_L, C_D, Cp) into :data:`REF_FIXTURE`, the stored
reference of the slow test ``tests/solver/test_wake_slow.py``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from solver_fmu.cases import FIG4, PAPER_STORE_INTERVAL, paper_ramp
from solver_fmu.config import SolverConfig, WakeConfig
from solver_fmu.io import load_result, save_result
from solver_fmu.run import simulate, start_state
from solver_fmu.solver import Solver

#: option → SolverConfig overrides
OPTIONS: dict[str, dict] = {
    "default": {"domain": (-2.0, 4.0, -2.0, 2.0), "wake": None},  # the default today: the paper's domain
    "x8": {"domain": (-2.0, 8.0, -2.0, 2.0), "wake": None},
    "ref": {"domain": (-2.0, 16.0, -4.0, 4.0), "wake": None},
    "buffer": {"domain": (-2.0, 4.0, -2.0, 2.0), "wake": WakeConfig(lateral=0.5)},  # preset "buffer"
    "buffer-x": {"domain": (-2.0, 4.0, -2.0, 2.0), "wake": WakeConfig(lateral=0.0)},  # outflow band only
    # the same at a fixed Δt = 0.0024 (the gust's step throughout): the case's sensitivity to Δt
    "buffer-x-dt": {"domain": (-2.0, 4.0, -2.0, 2.0), "wake": WakeConfig(lateral=0.0), "dt": 0.0024},
    "default-dt": {"domain": (-2.0, 4.0, -2.0, 2.0), "wake": None, "dt": 0.0024},
}


def case_config(case: str, option: str) -> SolverConfig:
    over = dict(OPTIONS[option])
    if case == "pitch":
        return SolverConfig(motion=paper_ramp(0.4), gust=None, store_interval=PAPER_STORE_INTERVAL, **over)
    if case == "fig4":
        return FIG4(**over)
    raise SystemExit(f"unknown case {case!r}")


def run(case: str, option: str, out: Path) -> None:
    cfg = case_config(case, option)
    t0 = time.perf_counter()
    res = simulate(cfg)
    path = save_result(res, out / f"{case}_{option}.nc")
    print(json.dumps({"case": case, "option": option, "file": str(path), "wall_s": round(time.perf_counter() - t0, 1),
                      "steps": res.timings["steps"], "march_s": round(res.timings["march_s"], 1),
                      "precursor_s": round(res.timings["precursor_s"], 1), "cl_end": float(res.cl[-1]),
                      "cd0": float(res.cd[0])}), flush=True)


#: The reference loads the slow test compares against (written by ``store-ref``).
REF_FIXTURE = Path(__file__).resolve().parents[1] / "tests" / "fixtures" / "wake_ref17.npz"


def store_ref(out: Path) -> None:
    arrays = {}
    for case in ("pitch", "fig4"):
        ref = load_result(out / f"{case}_ref.nc")
        for name in ("t", "cl", "cd", "cp"):
            arrays[f"{case}_{name}"] = np.asarray(getattr(ref, name), np.float64)
        arrays[f"{case}_config"] = np.asarray(ref.config.to_json())
    tmp = REF_FIXTURE.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(REF_FIXTURE)
    print(REF_FIXTURE, REF_FIXTURE.stat().st_size, "bytes")


def rms_rel(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - ref) ** 2)) / np.max(np.abs(ref)))


def compare(out: Path, window: float = 6.0) -> None:
    for case in ("pitch", "fig4"):
        ref_path = out / f"{case}_ref.nc"
        if not ref_path.exists():
            continue
        ref = load_result(ref_path)
        for path in sorted(out.glob(f"{case}_*.nc")):
            option = path.stem[len(case) + 1:]
            if option == "ref":
                continue
            r = load_result(path)
            n = min(len(r.t), len(ref.t))
            if not np.allclose(r.t[:n], ref.t[:n], atol=1e-9):
                raise SystemExit(f"{path}: time grid differs from the reference")
            m = r.t[:n] <= window + 1e-9
            cp = [rms_rel(r.cp[:n][m, k], ref.cp[:n][m, k]) for k in range(ref.cp.shape[1])]
            cl, cd = rms_rel(r.cl[:n][m], ref.cl[:n][m]), rms_rel(r.cd[:n][m], ref.cd[:n][m])
            row = {"case": case, "option": option, "cl_%": 100 * cl, "cd_%": 100 * cd, "cp_max_%": 100 * max(cp),
                   "cp_worst_sensor": int(np.argmax(cp)) + 1, "cd0_%": 100 * (r.cd[0] / ref.cd[0] - 1),
                   "cl6": float(r.cl[:n][m][-1]), "cl6_ref": float(ref.cl[:n][m][-1]),
                   "cd0": float(r.cd[0]), "cd0_ref": float(ref.cd[0])}
            print(json.dumps({k: round(float(v), 4) if isinstance(v, float | np.floating) else v
                              for k, v in row.items()}), flush=True)


def cost(options: list[str], steps: int, repeats: int, dt: float, t_start: float) -> None:
    """ms per step (wall and CPU time of this process) of each option at the same Δt, from the
    steady start advanced to ``t_start`` (1.0 + 4Δt: into the ramp, where the Schur solves iterate)."""
    solvers = {}
    for opt in options:
        s = Solver(case_config("pitch", opt).replace(dt=dt))
        start_state(s)
        s.advance(t_start)
        solvers[opt] = s
    wall: dict[str, list[float]] = {o: [] for o in options}
    cpu: dict[str, list[float]] = {o: [] for o in options}
    for _ in range(repeats):
        for opt, s in solvers.items():
            t0, c0 = time.perf_counter(), time.process_time()
            for _ in range(steps):
                s.step()
            wall[opt].append(1e3 * (time.perf_counter() - t0) / steps)
            cpu[opt].append(1e3 * (time.process_time() - c0) / steps)
    base_w, base_c = min(wall[options[0]]), min(cpu[options[0]])
    for opt in options:
        print(json.dumps({"option": opt, "wall_ms": [round(v, 2) for v in wall[opt]],
                          "cpu_ms": [round(v, 2) for v in cpu[opt]], "ratio_wall": round(min(wall[opt]) / base_w, 3),
                          "ratio_cpu": round(min(cpu[opt]) / base_c, 3)}), flush=True)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.wake")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--case", required=True, choices=("pitch", "fig4"))
    r.add_argument("--option", required=True)
    r.add_argument("--out", type=Path, default=Path("/work/data/ref17"))
    c = sub.add_parser("compare")
    c.add_argument("--out", type=Path, default=Path("/work/data/ref17"))
    k = sub.add_parser("cost")
    k.add_argument("--options", nargs="+", default=list(OPTIONS))
    k.add_argument("--steps", type=int, default=40)
    k.add_argument("--repeats", type=int, default=3)
    k.add_argument("--dt", type=float, default=0.012)
    k.add_argument("--t-start", type=float, default=1.048)
    sr = sub.add_parser("store-ref")
    sr.add_argument("--out", type=Path, default=Path("/work/data/ref17"))
    a = p.parse_args(argv)
    if a.cmd == "run":
        a.out.mkdir(parents=True, exist_ok=True)
        run(a.case, a.option, a.out)
    elif a.cmd == "compare":
        compare(a.out)
    elif a.cmd == "store-ref":
        store_ref(a.out)
    else:
        cost(a.options, a.steps, a.repeats, a.dt, a.t_start)


if __name__ == "__main__":
    main()
