"""Co-simulation benchmark: FMI overhead of the two FMUs against their libraries, same run.

``run() -> dict`` (``bench/run.py``; ``python -m bench.cosim`` prints it). Needs the built FMUs
(``make fmus``; built into a temporary folder if ``build/`` lacks them) and a model artifact
(``--model``, default the test fixture ``tests/fixtures/model-tiny``).

1. estimator: one cycle of ``OnlineEstimator.step`` + ``summary`` (the library calls the FMU
   makes) vs the FMU's set Cp[1..11] → doStep → get the 26 estimate outputs through fmpy,
   M = 200, interleaved, medians. Goal: overhead ≤ 0.5 ms.
2. solver: ``Solver.advance(t + h)`` + ``diagnostics()`` vs the FMU's doStep + get the 15
   outputs, on the model's grid (start from rest, no crop file), medians per communication step.
3. slices: the estimator FMU's cycle (set inputs → doStep → get outputs, M = 200) with 0, 1 and 3
   vorticity slices, interleaved, medians; and the master's whole co-simulated step (solver +
   sensors + estimator) with 0 and 3 slices over a short window.
4. native: the C estimator FMU (``LatentGustEstimatorC``, built here for ``--native-model``,
   default the shipped model) against the Python estimator FMU on the same model, the same
   cycle (set Cp[1..11] → doStep → get the 26 estimate outputs), M = 200, interleaved, medians;
   with the floating-point work of one cycle and the GFLOP/s each reaches.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from latentgust_contract.card import SHIPPED_MODEL

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "model-tiny"
SHIPPED = ROOT / SHIPPED_MODEL


def _fmus(folder: Path) -> dict[str, Path]:
    from orchestration.fmubuild.build import ESTIMATOR, SOLVER, build_fmu

    out = {}
    for spec in (SOLVER, ESTIMATOR):
        p = folder / f"{spec[3]}.fmu"
        out[spec[3]] = p if p.is_file() else build_fmu(spec, Path(tempfile.mkdtemp(prefix="bench-fmu-")))
    return out


def bench_estimator(fmu_path: Path, model_path: Path, cycles: int = 200, M: int = 200) -> dict:
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
    from orchestration.fmi import FMU
    from orchestration.master import CP, CP_EST, EST, HEALTH

    model = load_model(model_path)
    lib = OnlineEstimator(model, EstimatorSettings(ensemble_size=M))
    rng = np.random.default_rng(3)
    cp0 = lib.summary()["Cp"][0]
    ys = cp0 + 0.01 * rng.standard_normal((cycles, 11))
    fmu = FMU(fmu_path, "bench-estimator")
    fmu.initialize({"model_path": str(model_path), "ensemble_size": M})
    h = float(fmu.real(["model_dt"])[0])
    t_lib, t_fmu = [], []
    for k, y in enumerate(ys):
        t = time.perf_counter()
        lib.step(y)
        lib.summary()
        t_lib.append(time.perf_counter() - t)
        t = time.perf_counter()
        fmu.set(dict(zip(CP, y, strict=True)))
        fmu.do_step(k * h, h)
        fmu.real(EST + HEALTH + CP_EST)
        t_fmu.append(time.perf_counter() - t)
    fmu.close()
    lib_ms, fmu_ms = 1e3 * np.median(t_lib), 1e3 * np.median(t_fmu)
    return {"M": M, "cycles": cycles, "latent_dim": model.n, "library_cycle_ms": round(lib_ms, 3),
            "fmu_cycle_ms": round(fmu_ms, 3), "overhead_ms": round(fmu_ms - lib_ms, 3), "goal_overhead_ms": 0.5}


def bench_solver(fmu_path: Path, model_path: Path, steps: int = 10, substeps: int = 4) -> dict:
    import json as _json

    from orchestration.fmi import FMU
    from orchestration.master import CP, LOADS
    from solver_fmu.config import GustConfig, MotionConfig, SolverConfig
    from solver_fmu.solver import Solver

    g = _json.loads((model_path / "card.json").read_text())["grid"]
    h = float(_json.loads((model_path / "card.json").read_text())["forecast"]["dt"])
    gust = GustConfig(Dy=0.58, sigma_x=0.08, sigma_y=0.08, y0=0.07, t0=0.5)
    cfg = SolverConfig(reynolds=g["reynolds"], dx=g["dx"], domain=tuple(g["domain"]), crop=tuple(g["crop"]),
                       motion=MotionConfig(K=1.125), gust=gust, start="rest", t_final=1e6, dt=h / substeps)
    s = Solver(cfg)
    fmu = FMU(fmu_path, "bench-solver")
    p = {"reynolds": g["reynolds"], "dx": g["dx"], "K": 1.125, "gust_Dy": 0.58, "gust_sigma": 0.08, "gust_y0": 0.07,
         "gust_t0": 0.5, "start": "rest", "communication_step": h, "substeps": substeps}
    p.update({f"domain[{i + 1}]": v for i, v in enumerate(g["domain"])})
    p.update({f"crop[{i + 1}]": v for i, v in enumerate(g["crop"])})
    fmu.initialize(p)
    t_lib, t_fmu = [], []
    for k in range(steps):
        t = time.perf_counter()
        s.advance((k + 1) * h)
        s.diagnostics()
        t_lib.append(time.perf_counter() - t)
        t = time.perf_counter()
        fmu.do_step(k * h, h)
        fmu.real(CP + LOADS)
        t_fmu.append(time.perf_counter() - t)
    fmu.close()
    lib_ms, fmu_ms = 1e3 * np.median(t_lib[1:]), 1e3 * np.median(t_fmu[1:])
    return {"grid_dx": g["dx"], "substeps": substeps, "steps": steps, "library_step_ms": round(lib_ms, 2),
            "fmu_step_ms": round(fmu_ms, 2), "overhead_ms": round(fmu_ms - lib_ms, 2)}


def bench_slices(fmus: dict[str, Path], model_path: Path, cycles: int = 30, steps: int = 10, M: int = 200) -> dict:
    from orchestration.fmi import FMU
    from orchestration.master import CP, CP_EST, EST, HEALTH, CosimCase
    from orchestration.master import run as cosim
    from orchestration.slices import variable_names
    from solver_fmu.cases import SLICE_X

    ny = len(json.loads((model_path / "card.json").read_text())["grid"]["y"])
    rng = np.random.default_rng(4)
    units = {}
    for k in (0, 1, 3):
        f = FMU(fmus["LatentGustEstimator"], f"bench-slices-{k}")
        f.initialize({"model_path": str(model_path), "ensemble_size": M,
                      "slices": json.dumps(list(SLICE_X[:k])) if k else "none"})
        units[k] = (f, variable_names(range(1, k + 1), ny), [], [])
    h = float(units[0][0].real(["model_dt"])[0])
    for c in range(cycles):
        cp = -0.5 + 0.01 * rng.standard_normal(11)
        for f, names, times, cpu in units.values():
            t, tc = time.perf_counter(), time.process_time()
            f.set(dict(zip(CP, cp, strict=True)))
            if names:
                f.set(dict(zip(names, 0.1 * rng.standard_normal(len(names)), strict=True)))
            f.do_step(c * h, h)
            f.real(EST + HEALTH + CP_EST)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - tc)
    out = {"M": M, "rows_per_slice": ny}
    for k, (f, _, times, cpu) in units.items():  # CPU time: less sensitive to a shared machine's load
        f.close()
        out[f"estimator_cycle_ms_{k}_slices"] = round(1e3 * float(np.median(times)), 2)
        out[f"estimator_cycle_cpu_ms_{k}_slices"] = round(1e3 * float(np.median(cpu)), 2)
    base = CosimCase(t_final=steps * h, start="rest", substeps=4, ensemble_size=M, field_every=10**6)
    for k in (0, 3, 0, 3):  # interleaved, twice
        tc = time.process_time()
        res = cosim(fmus["LatentGustSolver"], fmus["LatentGustEstimator"], base, model_path=model_path, slices=k)
        out.setdefault(f"cosim_step_ms_{k}_slices", []).append(round(res.timings["per_step_ms"], 1))
        out.setdefault(f"cosim_run_cpu_s_{k}_slices", []).append(round(time.process_time() - tc, 2))
    return out


def cycle_flops(model_path: Path, M: int) -> float:
    """Floating-point operations of one native cycle: the forecast (one dense stack per RK4 stage),
    the loads head on the forecast and on the analysis ensemble, the sEnKF analysis (d = 11) and
    the Gramian's Jacobians; 2 per multiply-add, tanh and the O(M n) updates not counted."""
    from torch import nn

    from estimator_fmu.artifact import load_model

    model = load_model(model_path)
    macs = lambda seq: sum(m.in_features * m.out_features for m in seq if isinstance(m, nn.Linear))  # noqa: E731
    stages = 4 if model.forecast.method == "rk4" else 1
    n, d = model.n, 11
    jac = sum(m.in_features * m.out_features for m in model.loads if isinstance(m, nn.Linear)) * n
    analysis = M * d * d + M * d * n + M * d * n  # BmᵀBm, BmᵀAf, T X
    return 2.0 * (M * (stages * macs(model.forecast.rhs) + 2 * macs(model.loads)) + M * jac + analysis)


def bench_native(python_fmu: Path, model_path: Path, cycles: int = 100, M: int = 200) -> dict:
    from orchestration.fmi import FMU
    from orchestration.fmubuild.native import build_native_fmu
    from orchestration.master import CP, CP_EST, EST, HEALTH

    t = time.perf_counter()
    native_fmu = build_native_fmu(model_path, Path(tempfile.mkdtemp(prefix="bench-native-")))
    build_s = time.perf_counter() - t
    py = FMU(python_fmu, "bench-python")
    py.initialize({"model_path": str(model_path), "ensemble_size": M})
    c = FMU(native_fmu, "bench-native")
    c.initialize({"ensemble_size": M})
    h = float(c.real(["model_dt"])[0])
    rng = np.random.default_rng(3)
    cp0 = py.real(CP_EST[:11])
    times = {"python": [], "native": []}
    cpu = {"python": [], "native": []}
    for k in range(cycles):
        y = cp0 + 0.01 * rng.standard_normal(11)
        for name, f in (("python", py), ("native", c)):
            t, tc = time.perf_counter(), time.process_time()
            f.set(dict(zip(CP, y, strict=True)))
            f.do_step(k * h, h)
            f.real(EST + HEALTH + CP_EST)
            times[name].append(time.perf_counter() - t)
            cpu[name].append(time.process_time() - tc)
    py.close()
    c.close()
    flops = cycle_flops(model_path, M)
    out = {"model": model_path.name, "M": M, "cycles": cycles, "native_build_s": round(build_s, 1),
           "cycle_mflop": round(flops / 1e6, 1)}
    for name, ts in times.items():  # CPU time as well: less sensitive to a shared machine's load
        ms, cms = 1e3 * float(np.median(ts)), 1e3 * float(np.median(cpu[name]))
        out[f"{name}_cycle_ms"] = round(ms, 3)
        out[f"{name}_cycle_cpu_ms"] = round(cms, 3)
        out[f"{name}_gflops"] = round(flops / (ms * 1e-3) / 1e9, 2)
        out[f"{name}_gflops_cpu"] = round(flops / (cms * 1e-3) / 1e9, 2)
    out["speedup"] = round(out["python_cycle_ms"] / out["native_cycle_ms"], 2)
    out["speedup_cpu"] = round(out["python_cycle_cpu_ms"] / out["native_cycle_cpu_ms"], 2)
    return out


def run(model: Path = FIXTURE, fmus: Path = ROOT / "build", cycles: int = 200, steps: int = 10,
        parts: tuple[str, ...] = ("estimator", "solver", "slices", "native"), native_model: Path = SHIPPED) -> dict:
    import torch

    torch.set_num_threads(1)
    paths = _fmus(Path(fmus))
    benches = {"estimator": lambda: bench_estimator(paths["LatentGustEstimator"], Path(model), cycles),
               "solver": lambda: bench_solver(paths["LatentGustSolver"], Path(model), steps),
               "slices": lambda: bench_slices(paths, Path(model)),
               "native": lambda: bench_native(paths["LatentGustEstimator"], Path(native_model), min(cycles, 100))}
    return {name: benches[name]() for name in parts}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", type=Path, default=FIXTURE)
    ap.add_argument("--fmus", type=Path, default=ROOT / "build")
    ap.add_argument("--cycles", type=int, default=200)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--native-model", type=Path, default=SHIPPED, help="model of the native-vs-Python part")
    ap.add_argument("--only", choices=["estimator", "solver", "slices", "native"], help="run one part")
    a = ap.parse_args()
    parts = (a.only,) if a.only else ("estimator", "solver", "slices", "native")
    print(json.dumps(run(a.model, a.fmus, a.cycles, a.steps, parts, a.native_model), indent=2))
