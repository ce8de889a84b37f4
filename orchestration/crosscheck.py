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
* ``LatentGustSolver``: none — its defaults (paper grid, steady start) compute a 20-unit precursor
  first, minutes of work that ``make fmus`` should not do.

Usage: ``python -m orchestration.fmubuild`` writes ``<out>/cross-check/`` after the FMUs.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np

TOOL, VERSION = "LatentGust", "0.1.0"
N = 11
STEP, STOP = 0.024, 1.2  # 50 communication steps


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


def _write(root: Path, fmu: Path, model: str, inputs: dict | None, t_in, ref: dict, readme: str) -> Path:
    d = folder(root, model)
    d.mkdir(parents=True, exist_ok=True)
    shutil.copy(fmu, d / f"{model}.fmu")
    if inputs is not None:
        write_csv(d / f"{model}_in.csv", t_in, inputs)
    write_csv(d / f"{model}_ref.csv", ref.pop("time"), ref)
    (d / f"{model}_ref.opt").write_text(f"StepSize,{STEP!r}\nStartTime,0.0\nStopTime,{STOP!r}\nRelTol,1e-12\n")
    (d / "ReadMe.txt").write_text(readme)
    return d


def _grid() -> np.ndarray:
    return np.arange(int(round(STOP / STEP)) + 1) * STEP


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
    """Write the folders under ``root`` for the FMUs in ``fmus`` ({'sensor': …, 'estimator': …})."""
    out = []
    if "sensor" in fmus:
        out.append(sensor_case(root, fmus["sensor"]))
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
