"""Cross-check folders in the FMI Cross-Check layout (``modelica/fmi-cross-check``): per FMU,
``fmus/2.0/cs/linux64/LatentGust/<version>/<Model>/`` holds ``<Model>.fmu``, ``<Model>_ref.csv``
(the reference result), ``<Model>_in.csv`` (the inputs, at every communication point),
``<Model>_ref.opt`` (StepSize, StartTime, StopTime, RelTol) and ``ReadMe.txt``. The FMU's own
start values are used (the layout has no parameters). :func:`resimulate` runs a folder with fmpy
as a cross-check importer would.

* ``LatentGustSensor``: sine inputs; the reference comes from the NumPy transcription of the draw
  (:mod:`orchestration.sensor_fmu.reference`), not from the binary.
* ``LatentGustEstimator`` (only when it bundles a model: the layout cannot set ``model_path``): the
  card's mean Cp plus a small sine as the readings; the reference is fmpy's run at build time (a
  regression reference: the estimator's library equivalence is tested elsewhere).
* ``LatentGustSolver``: its defaults (the paper grid, the Fig. 5 ramp and gust, a steady start)
  over 10 communication steps (``StopTime`` 0.24, before the gust); the steady start comes from the
  precursor state the package ships (``solver_fmu/resources/precursor/``, the same case's), so
  neither the build nor a host marches the 20-unit precursor. The reference is the library's run
  (``solver_fmu.Solver``), not the FMU's. No folder (a warning) when that state is neither shipped
  nor cached for this solver: ``make precursor`` rewrites it.

Usage: ``python -m orchestration.fmubuild`` writes ``<out>/cross-check/`` after the FMUs.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np

TOOL, VERSION = "LatentGust", "0.1.0"
N = 11
STEP, STOP = 0.024, 1.2  # 50 communication steps
SOLVER_STOP = 0.24  # 10 steps of the paper grid (≈ 1 s after a 3 s set-up)
SOLVER_OUTPUTS = ("C_L", "C_D", "alpha", "alpha_dot", *(f"Cp[{i}]" for i in range(1, N + 1)))


def folder(root: Path, model: str) -> Path:
    return Path(root) / "fmus" / "2.0" / "cs" / "linux64" / TOOL / VERSION / model


def write_csv(path: Path, t: np.ndarray, columns: dict[str, np.ndarray]) -> None:
    names = ['"time"', *[f'"{n}"' for n in columns]]
    rows = np.column_stack([t, *columns.values()])
    with open(path, "w") as f:
        f.write(",".join(names) + "\n")
        for r in rows:
            f.write(",".join(repr(float(v)) for v in r) + "\n")


def read_csv(path: Path) -> np.ndarray:
    """A cross-check CSV as a structured array (fmpy's reader; quoted names)."""
    from fmpy.util import read_csv as fmpy_read

    return fmpy_read(str(path))


def read_opt(path: Path) -> dict[str, float]:
    return {k: float(v) for k, v in (line.split(",") for line in Path(path).read_text().split() if line)}


def _write(root: Path, fmu: Path, model: str, inputs: dict | None, t_in, ref: dict, readme: str,
           step: float = STEP, stop: float = STOP) -> Path:
    d = folder(root, model)
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(fmu, d / f"{model}.fmu")
    if inputs is not None:
        write_csv(d / f"{model}_in.csv", t_in, inputs)
    write_csv(d / f"{model}_ref.csv", ref.pop("time"), ref)
    (d / f"{model}_ref.opt").write_text(f"StepSize,{step!r}\nStartTime,0.0\nStopTime,{stop!r}\nRelTol,1e-12\n")
    (d / "ReadMe.txt").write_text(readme)
    return d


def _grid(step: float = STEP, stop: float = STOP) -> np.ndarray:
    return np.arange(int(round(stop / step)) + 1) * step


def sensor_case(root: Path, fmu: Path) -> Path:
    from .sensor_fmu.build import VARIABLES
    from .sensor_fmu.reference import readings

    start = {v.name: v.start for v in VARIABLES}
    t = _grid()
    truth = np.sin(2.0 * t[:, None] + np.arange(N)) * 0.5 - 0.2
    out = readings(truth[:-1], [start[f"cp_std[{i}]"] for i in range(1, N + 1)], start["noise_variance"],
                   start["bias"], start["dropout"], start["seed"])
    out = np.vstack([np.full(N, np.nan), out])  # t = 0: no reading yet; row k: the input of t_{k-1}
    readme = ("LatentGustSensor: pressure-sensor model, reading = Cp_true + bias + sigma z, NaN with probability "
              "dropout (sources/sensor.c). Default parameters. Inputs Cp_true[i] sampled at every communication "
              "point; the output after doStep(t_k, h) is the reading of the input set before it, so the reference "
              "at t_{k+1} is the reading of Cp_true(t_k); at t = 0 there is no reading (NaN). Reference from the "
              "NumPy transcription of the draw (orchestration/sensor_fmu/reference.py), not from the binary.\n")
    return _write(root, fmu, "LatentGustSensor", {f"Cp_true[{i}]": truth[:, i - 1] for i in range(1, N + 1)}, t,
                  {"time": t, **{f"Cp[{i}]": out[:, i - 1] for i in range(1, N + 1)}}, readme)


def solver_case(root: Path, fmu: Path) -> Path | None:
    """The solver's folder, or None (a warning) when its default case would march its precursor."""
    from solver_fmu.fmu.latentgust_solver import LatentGustSolver
    from solver_fmu.run import precursor_ready, start_state
    from solver_fmu.solver import Solver

    slave = LatentGustSolver(instance_name="cross-check")  # the FMU's start values
    solver = Solver(slave.config())
    if not precursor_ready(solver):
        print("cross-check: no LatentGustSolver folder: the steady precursor of its default case is neither "
              "shipped nor cached (make precursor writes it)", file=sys.stderr)
        return None
    start_state(solver)
    step = float(slave.p["communication_step"])
    t = _grid(step, SOLVER_STOP)
    rows = []
    for k in range(len(t)):
        if k:
            solver.advance(t[k])
        d = solver.diagnostics()
        rows.append([d.cl, d.cd, d.alpha, d.alpha_dot, *d.cp])
    rows = np.asarray(rows, float)
    p = slave.p
    readme = ("LatentGustSolver: 2D incompressible flow about the pitching NACA 0012 with a Gaussian gust "
              f"(solver_fmu). Default parameters: the paper's grid (dx {p['dx']:g}), the ramp (K {p['K']:g} from "
              f"t = {p['t_ramp']:g}) and the gust (t0 = {p['gust_t0']:g}) of Fig. 5, a steady start from the "
              "precursor state shipped in resources/solver_fmu/resources/precursor/ (no precursor is marched). "
              f"{len(t) - 1} communication steps, before the ramp and the gust: the steady flow at alpha = "
              f"{p['alpha0']:g}. The input alpha_in is ignored by the default motion ({p['motion']}); _in.csv "
              "holds it at 0. Reference: the library's run (solver_fmu.Solver) of the same configuration at "
              "build time, not the FMU's.\n")
    return _write(root, fmu, "LatentGustSolver", {"alpha_in": np.zeros(len(t))}, t,
                  {"time": t, **{n: rows[:, i] for i, n in enumerate(SOLVER_OUTPUTS)}}, readme, step, SOLVER_STOP)


def estimator_case(root: Path, fmu: Path) -> Path | None:
    """The estimator's folder, or None when the FMU bundles no model."""
    from fmpy import simulate_fmu

    with zipfile.ZipFile(fmu) as z:
        card = "resources/model/card.json"
        if card not in z.namelist():
            return None
        card = json.loads(z.read(card))
    mean = np.asarray(card["normalisation"]["cp"]["mean"], float)
    step = float(card["forecast"]["dt"])
    if abs(step - STEP) > 1e-12:
        return None  # the layout's StepSize is shared; another Δt would need its own grid
    t = _grid()
    cp = mean + 0.05 * np.sin(3.0 * t[:, None] + np.arange(N))
    inputs = {f"Cp[{i}]": cp[:, i - 1] for i in range(1, N + 1)}
    d = folder(root, "LatentGustEstimator")
    d.mkdir(parents=True, exist_ok=True)
    write_csv(d / "LatentGustEstimator_in.csv", t, inputs)
    outputs = ["C_L_mean", "C_L_std", "alpha_mean", "alpha_std", "n_assimilated"]
    with contextlib.redirect_stdout(io.StringIO()):  # fmpy prints a warning per unconnected slice input
        res = simulate_fmu(str(fmu), start_time=0.0, stop_time=STOP, output_interval=STEP,
                           input=read_csv(d / "LatentGustEstimator_in.csv"), output=outputs)
    readme = ("LatentGustEstimator: latent EnKF on the bundled model (resources/model). Default parameters. Inputs "
              "Cp[i]: the card's mean Cp plus 0.05 sin(3t + i). Reference: fmpy's run when the FMU was built "
              "(a regression reference; the filter's equivalence with the library is tested in the project).\n")
    return _write(root, fmu, "LatentGustEstimator", inputs, t, {"time": res["time"], **{n: res[n] for n in outputs}},
                  readme)


def build_cross_check(root: Path, fmus: dict[str, Path]) -> list[Path]:
    """Write the folders under ``root`` for the FMUs in ``fmus`` ({'sensor': …, 'solver': …, 'estimator': …})."""
    out = []
    if "sensor" in fmus:
        out.append(sensor_case(root, fmus["sensor"]))
    if "solver" in fmus and (d := solver_case(root, fmus["solver"])) is not None:
        out.append(d)
    if "estimator" in fmus and (d := estimator_case(root, fmus["estimator"])) is not None:
        out.append(d)
    return out


def resimulate(d: Path) -> tuple[np.ndarray, np.ndarray]:
    """(reference, fmpy's result) of the cross-check folder ``d``, on the reference's columns."""
    from fmpy import simulate_fmu

    model = d.name
    opt, ref = read_opt(d / f"{model}_ref.opt"), read_csv(d / f"{model}_ref.csv")
    inp = d / f"{model}_in.csv"
    with contextlib.redirect_stdout(io.StringIO()):
        res = simulate_fmu(str(d / f"{model}.fmu"), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                           output_interval=opt["StepSize"], relative_tolerance=opt["RelTol"],
                           input=read_csv(inp) if inp.exists() else None, output=list(ref.dtype.names[1:]))
    return ref, res
