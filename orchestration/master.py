"""The co-simulation master: plant (solver FMU or replay) → sensor chain → estimator FMU, stepped
at the model's forecast Δt, recorded. It reaches both units only through FMI calls (:mod:`.fmi`;
the replay plant has the same interface) and takes its variable names, start values and the card
summary from the contract (:mod:`latentgust_contract`); it imports neither unit's package.

The loop reads like ``fmpy.simulation.simulateCS``: set-up (:func:`_open`: instantiate, initialise,
check the solver against the card, build the sensor chain), then per communication point
set inputs → doStep → get outputs → record (:func:`_loop`).

Step order (``order="gauss-seidel"``, the default; ``docs/cosim.md``): at communication point
t_k the solver steps t_{k−1} → t_k, its Cp(t_k) go through the sensor model into the estimator,
which then steps (forecast t_{k−1} → t_k, analysis with y_k); truth and estimate are recorded
with the same time stamp. ``order="jacobi"`` hands the estimator the readings of t_{k−1}
(what a master that steps both units from the previous values does) — for comparisons only.

Vorticity slices (``CosimCase.slices`` or ``run(..., slices=...)``: 'none', 1, 3 or x positions;
:mod:`.slices`): the solver FMU's ``omega_slice`` outputs go through their own seeded Gaussian sensor
model into the estimator's ``omega_slice`` inputs, in the same step order as the Cp.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from latentgust_contract.card import CardSummary, wake_parameter
from latentgust_contract.case import CosimCase
from latentgust_contract.signals import CP, CP_EST, EST, HEALTH, HEALTH_COUNTS, LOADS, N_SENSORS, case_parameters, names
from latentgust_contract.signals import SOLVER as _SOLVER

from .errors import CosimError, ModelCardMismatchError, ModelNotFoundError
from .fmi import FMU
from .outputs import new_work_folder
from .sensor_fmu.unit import SensorUnit
from .sensors import Observation, PivSensor, SensorChain
from .slices import check_slices, estimator_parameter, resolve, solver_slice_x, variable_names

__all__ = ["CP", "CP_EST", "EST", "HEALTH", "HEALTH_COUNTS", "LOADS", "N_SENSORS", "CosimCase", "CosimResult",
           "PivSensor", "errors", "run", "solver_parameters", "check_against_card"]
LOADS = list(LOADS)


class Plant(Protocol):
    """What the master uses of the solver FMU (:class:`orchestration.fmi.FMU`) or the replay plant."""

    def initialize(self, start_values: dict) -> None: ...
    def real(self, names) -> np.ndarray: ...
    def integer(self, names) -> list[int]: ...
    def string(self, name: str) -> str: ...
    def do_step(self, t: float, h: float) -> None: ...
    def close(self) -> None: ...


class Recorder(Protocol):
    """What the master calls on a recorder (:class:`orchestration.recorder.McapRecorder`)."""

    def begin(self, meta: dict) -> None: ...
    def step(self, t, truth, reading, est, fields=None, slices=None, piv=None) -> None: ...
    def end(self) -> None: ...
    def abort(self) -> None: ...


@dataclass
class CosimResult:
    t: np.ndarray
    truth: dict[str, np.ndarray]          # C_L, C_D, alpha, alpha_dot, Cp (K+1, 11)
    readings: np.ndarray                  # (K+1, 11), NaN = dropped; row 0 NaN (no reading at t0)
    estimate: dict[str, np.ndarray]       # <q>_mean, <q>_std, Cp_mean, Cp_std, innovation_rms, spread, n_assimilated
    fields_t: np.ndarray                  # times of the vorticity snapshots
    true_fields: np.ndarray               # (S, ny, nx)
    est_fields: np.ndarray                # (S, ny, nx)
    crop: list[float]
    card: CardSummary
    card_digest: str
    case: CosimCase
    timings: dict = field(default_factory=dict)
    std_fields: np.ndarray | None = None  # (S, ny, nx) ensemble std of the decoded vorticity (case.field_std)
    slice_x: tuple[float, ...] = ()       # x of the assimilated slices (empty: pressure only)
    slice_truth: np.ndarray | None = None     # (K+1, k, ny) solver vorticity on the slices
    slice_readings: np.ndarray | None = None  # (K+1, k, ny) sensor readings; row 0 NaN


def check_against_card(solver: Plant, card: CardSummary) -> None:
    """Compare the solver FMU's Re, Δx, crop (extent and shape), wake rule and sensor fractions with
    the card's (after both are initialised); raise :class:`ModelCardMismatchError` listing all."""
    bad = []

    def cmp(label, got, want, tol=1e-9):
        got, want = np.atleast_1d(np.asarray(got, float)), np.atleast_1d(np.asarray(want, float))
        if got.shape != want.shape or not np.allclose(got, want, rtol=0, atol=tol):
            bad.append(f"{label}: solver {got.tolist()} vs card {want.tolist()}")

    cmp("reynolds", solver.real(["reynolds"]), card.reynolds)
    cmp("dx", solver.real(["dx"]), card.dx, 1e-12)
    cmp("crop", solver.real(names("crop", signals=_SOLVER)), card.crop)
    got_wake = json.loads(solver.string("wake_config"))
    if got_wake != card.wake:
        bad.append(f"wake: solver {got_wake} vs card {card.wake} (None: vorticity dropped at the edge)")
    cmp("crop shape (ny, nx)", solver.integer(["crop_ny", "crop_nx"]), [card.crop_ny, card.crop_nx], 0)
    cmp("sensor_fraction", solver.real(names("sensor_fraction", signals=_SOLVER)), card.sensor_fraction, 1e-9)
    if bad:
        raise ModelCardMismatchError(bad)


def solver_parameters(case: CosimCase, card: CardSummary, h: float, crop_file: str) -> dict:
    g = case.grid or {"reynolds": card.reynolds, "dx": card.dx, "domain": card.domain, "crop": card.crop,
                      "wake": card.wake}
    p = {"reynolds": float(g["reynolds"]), "dx": float(g["dx"]), "wake": wake_parameter(g.get("wake")),
         "motion": case.motion, "K": case.K,
         "gust": True, "gust_Dy": case.Dy, "gust_sigma": case.sigma, "gust_y0": case.y0, "gust_t0": case.t0,
         "start": case.start, "communication_step": h, "substeps": case.substeps, "crop_file": crop_file,
         "crop_every": 1 if case.piv != "none" else case.field_every, "slices_enabled": case.slices not in (0, ())}
    p.update({f"domain[{i + 1}]": float(v) for i, v in enumerate(g["domain"])})
    p.update({f"crop[{i + 1}]": float(v) for i, v in enumerate(g["crop"])})
    p.update(case.solver_parameters)
    return p


def estimator_parameters(case: CosimCase, model_path, files: dict, slice_xs) -> dict:
    """The estimator FMU's start values: the case's (signal-table rows with ``case``), the model and the files."""
    return {**case_parameters(case), "model_path": "" if model_path is None else str(Path(model_path).resolve()),
            "vorticity_file": files["estimate"], "vorticity_std_file": files["std"], "piv_file": files["piv"],
            "slices": estimator_parameter(slice_xs)}


#: start values a pressure-only estimator without files or a model path (the native C unit) does not declare
PYTHON_ONLY = ("model_path", "vorticity_file", "vorticity_std_file", "vorticity_every", "piv_file", "slices",
               "noise_variance_vorticity")


def supported_parameters(est: FMU, params: dict, case: CosimCase) -> dict:
    """``params`` less the :data:`PYTHON_ONLY` ones ``est`` does not declare (the native estimator:
    pressure only, its model compiled in)."""
    lacking = [k for k in params if k not in est.vars]
    if lacking and ([k for k in lacking if k not in PYTHON_ONLY] or case.slices not in (0, ()) or case.piv != "none"):
        raise CosimError(f"{est.path.name} lacks the parameters {lacking}: it assimilates the pressure only (no "
                         "slices, no PIV)")
    return {k: v for k, v in params.items() if k in est.vars}


def check_compiled_model(est: FMU, digest: str, model_path) -> None:
    """An estimator without ``model_path`` (its model compiled in) must have been built for ``model_path``."""
    if model_path is None or "model_path" in est.vars:
        return
    import hashlib

    want = hashlib.sha256((Path(model_path) / "card.json").read_bytes()).hexdigest()[:16]
    if digest != want:
        raise CosimError(f"{est.path.name} was built for the card {digest}, not {model_path} ({want}): rebuild it "
                         f"(python -m orchestration.fmubuild --model {model_path})")


def run(solver_fmu: str | Path | Plant, estimator_fmu: str | Path, case: CosimCase,
        model_path: str | Path | None = None, recorder: Recorder | None = None, workdir: str | Path | None = None,
        progress=None, *, slices=None, sensor_fmu: str | Path | None = None,
        chain_start: str = "zeros", decode=None) -> CosimResult:
    """Co-simulate ``case``; ``model_path`` None uses the model bundled in the estimator FMU.
    ``solver_fmu`` is the solver FMU's path, or a plant object with the same interface (the
    replay plant, :class:`orchestration.replay.ReplayPlant`). ``recorder`` (optional) gets
    ``begin(meta)``, ``step(...)`` and ``end()`` calls. ``slices`` (not None) replaces
    ``case.slices``: 'none', 1, 3 or a tuple of slice x (see :class:`CosimCase`).

    The Cp readings come from the sensor FMU ``sensor_fmu`` (None: ``LatentGustSensor.fmu`` beside
    the solver FMU; ``"python"``: the Python :class:`~orchestration.sensors.SensorModel`, which a
    plant object such as the replay always uses). ``chain_start`` (``order="jacobi-chain"`` only):
    what the first step's connected inputs are — 'zeros' (fmpy.ssp) or 'initial' (the units'
    initial outputs, as libcosim passes them). ``decode`` (ξ̄ (n,) → field (ny, nx), physical): the
    estimated field of a unit that writes none (the native one), from its ``xi_mean`` outputs."""
    if slices is not None:
        case = replace(case, slices=slices)
    if chain_start not in ("zeros", "initial"):
        raise CosimError(f"chain_start = {chain_start!r}: expected 'zeros' or 'initial'")
    sensor_path = _sensor_path(sensor_fmu, solver_fmu)
    if model_path is not None and not (Path(model_path) / "card.json").is_file():
        raise ModelNotFoundError(f"model artifact {model_path} not found (a folder with card.json and "
                                 "weights.safetensors)")
    slice_xs = resolve(case.slices, solver_slice_x(solver_fmu)) if case.slices not in (0, ()) else ()
    tmp = new_work_folder() if workdir is None else None  # records our PID: a later run sweeps it if we die
    work = Path(workdir or tmp)
    work.mkdir(parents=True, exist_ok=True)
    files = {"crop": str(work / "truth_vorticity.npy"), "estimate": str(work / "estimate_vorticity.npy"),
             "piv": str(work / "piv_reading.npy") if case.piv != "none" else "",
             "std": str(work / "estimate_vorticity_std.npy") if case.field_std else ""}
    timings = {"start": time.perf_counter()}
    est = FMU(estimator_fmu, "estimator")
    solver = unit = None
    ok = False
    try:
        est.initialize(supported_parameters(est, estimator_parameters(case, model_path, files, slice_xs), case))
        card, digest = CardSummary.from_json(est.string("card_summary")), est.string("card_digest")
        check_compiled_model(est, digest, model_path)
        h = float(est.real(["model_dt"])[0])
        solver = FMU(solver_fmu, "solver") if isinstance(solver_fmu, str | Path) else solver_fmu
        timings["estimator_ready"] = time.perf_counter()
        solver.initialize(solver_parameters(case, card, h, files["crop"]))
        timings["solver_ready"] = time.perf_counter()
        check_against_card(solver, card)
        link = _Link(solver, est, card, slice_xs, check_slices(solver, est))
        if sensor_path is not None:  # the pressure sensors as the native unit (orchestration/sensor_fmu/)
            unit = SensorUnit(sensor_path, case, card, h)
        sensors = SensorChain.build(case, card, len(slice_xs), files["piv"], pressure=unit)
        rec = _Record(case, card, digest, h, link, files, recorder, _mean_field(est, decode))
        if recorder is not None:
            recorder.begin({"case": case.to_dict(), "card_digest": digest, "card": card.to_dict(), "dt": h,
                            "slice_x": list(slice_xs), "piv": case.piv})
        n_steps = int(round(case.t_final / h))
        _loop(link, sensors, rec, case, h, n_steps, files, progress, timings, chain_start)
        ok = True
    finally:
        if unit is not None:
            unit.close()
        if solver is not None:
            solver.close()
        est.close()
        if recorder is not None:
            recorder.end() if ok else recorder.abort()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    t0, t1, t2 = timings["start"], timings["estimator_ready"], timings["solver_ready"]
    loop_s = timings["end"] - timings["loop"]
    return rec.result({"estimator_init_s": t1 - t0, "solver_init_s": t2 - t1, "loop_s": loop_s, "steps": n_steps,
                       "per_step_ms": 1e3 * loop_s / max(n_steps, 1)})


def _sensor_path(sensor_fmu, plant) -> Path | None:
    """The sensor FMU to read the Cp through, or None for the Python sensor model."""
    if sensor_fmu == "python" or (sensor_fmu is None and not isinstance(plant, str | Path)):
        return None
    path = Path(sensor_fmu) if sensor_fmu is not None else Path(plant).with_name("LatentGustSensor.fmu")
    if not path.is_file():
        raise CosimError(f"sensor FMU {path} not found: build it with `make fmus` (python -m orchestration.fmubuild), "
                         "or pass sensor_fmu='python' for the master's Python sensor model")
    return path


def _loop(link, sensors, rec, case, h, n_steps, files, progress, timings, chain_start="zeros") -> None:
    """Per communication point: set inputs → doStep → get outputs → record."""
    gauss_seidel, chain = case.order == "gauss-seidel", case.order == "jacobi-chain"
    rec.sample(0, sensors.initial(link))
    # Jacobi: every unit steps from the values of the previous point (the solver's initial
    # outputs for the first step, as libcosim transfers them after initialisation)
    previous = None if gauss_seidel or chain else sensors.read(link, files["crop"], with_piv=False)
    if chain:  # solver → sensor → estimator, each link one step late: (truth, reading) of the previous point
        cp0 = np.zeros(N_SENSORS) if chain_start == "zeros" else link.solver.real(CP)
        chained = (cp0, np.zeros(N_SENSORS) if chain_start == "zeros" else np.full(N_SENSORS, np.nan))
    timings["loop"] = time.perf_counter()
    for k in range(1, n_steps + 1):
        t = (k - 1) * h
        if chain:
            link.set_estimator_inputs(Observation(chained[1]), pressure=case.pressure)
        elif not gauss_seidel:
            link.set_estimator_inputs(previous, pressure=True)
        link.solver.do_step(t, h)
        if chain:  # the sensor samples the truth it was given before this step
            obs = Observation(sensors.pressure.read(chained[0], sensors._rng))
            chained = (link.solver.real(CP), obs.cp)
        else:
            obs = sensors.read(link, files["crop"])  # after the solver's step; the PIV file before the estimator's
        if gauss_seidel:
            link.set_estimator_inputs(obs, pressure=case.pressure)
        link.est.do_step(t, h)
        previous = obs
        rec.sample(k, obs)
        if progress is not None:
            progress(k, n_steps)
    timings["end"] = time.perf_counter()


class _Link:
    """The two units and the variable names resolved once: the solver's outputs the sensors read,
    the estimator's inputs they feed, the outputs the record takes."""

    def __init__(self, solver, est, card: CardSummary, slice_xs, solver_slices):
        self.solver, self.est, self.slice_xs = solver, est, tuple(slice_xs)
        self.ny, self.ks = int(card.crop_ny), len(slice_xs)
        self.solver_slice_names = variable_names(solver_slices, self.ny)
        self.est_slice_names = variable_names(range(1, self.ks + 1), self.ny)

    def set_estimator_inputs(self, obs, pressure: bool) -> None:
        self.est.set(dict(zip(CP, obs.cp if pressure else np.full(N_SENSORS, np.nan), strict=True)))
        if self.ks:
            self.est.set(dict(zip(self.est_slice_names, obs.slice_reading, strict=True)))

    def truth(self) -> dict:
        truth = dict(zip(LOADS, self.solver.real(LOADS), strict=True))
        truth["Cp"] = self.solver.real(CP)
        return truth

    def estimate(self) -> dict:
        e = dict(zip(EST + HEALTH, self.est.real(EST + HEALTH), strict=True))
        cpe = self.est.real(CP_EST)
        e["Cp_mean"], e["Cp_std"] = cpe[:N_SENSORS], cpe[N_SENSORS:]
        e.update({n: int(v) for n, v in zip(HEALTH_COUNTS, self.est.integer(HEALTH_COUNTS), strict=True)})
        return e


class _Record:
    """The in-memory record of a run (rows, snapshots, slices), and the recorder it feeds."""

    def __init__(self, case, card, digest, h, link, files, recorder, mean_field=None):
        self.case, self.card, self.digest, self.h, self.link, self.files = case, card, digest, h, link, files
        self.recorder, self.mean_field = recorder, mean_field
        self.t, self.truth, self.readings, self.est, self.slice_rows = [], [], [], [], []
        self.fields_t, self.true, self.est_f, self.std = [], [], [], []

    def sample(self, k: int, obs) -> None:
        """One row: the truth and estimate now, the reading of this step, a snapshot every field_every."""
        ks, ny, t = self.link.ks, self.link.ny, k * self.h
        sl = None
        if ks:
            sl = (obs.slice_truth.reshape(ks, ny), np.full((ks, ny), np.nan) if obs.slice_reading is None
                  else obs.slice_reading.reshape(ks, ny))
            self.slice_rows.append(sl)
        truth, e = self.link.truth(), self.link.estimate()
        self.t.append(t)
        self.truth.append(truth)
        self.readings.append(np.asarray(obs.cp, float))
        self.est.append(e)
        snap = None
        f = self.files
        if k % self.case.field_every == 0 and Path(f["crop"]).exists():  # both FMUs write at k = 0 too
            est_field = (np.load(f["estimate"]) if Path(f["estimate"]).exists()
                         else self.mean_field() if self.mean_field is not None else None)
            snap = (np.load(f["crop"]) if obs.crop is None else obs.crop, est_field)
            std = np.load(f["std"]) if f["std"] and Path(f["std"]).exists() else None
            self.fields_t.append(t)
            self.true.append(snap[0])
            self.est_f.append(snap[1] if snap[1] is not None else np.full_like(snap[0], np.nan))
            self.std.append(std if std is not None else np.full_like(snap[0], np.nan))
        if self.recorder is not None:
            self.recorder.step(t, truth, obs.cp, e, snap, slices=sl, piv=obs.piv)

    def result(self, timings: dict) -> CosimResult:
        stack = _stack
        truth = {q: np.array([r[q] for r in self.truth]) for q in self.truth[0]}
        est = {q: np.array([r[q] for r in self.est]) for q in self.est[0]}
        res = CosimResult(np.asarray(self.t), truth, np.asarray(self.readings), est, np.asarray(self.fields_t),
                          stack(self.true), stack(self.est_f), list(self.card.crop), self.card, self.digest,
                          self.case, timings)
        if self.case.field_std:
            res.std_fields = stack(self.std)
        if self.link.ks:
            res.slice_x = self.link.slice_xs
            res.slice_truth = np.array([r[0] for r in self.slice_rows])
            res.slice_readings = np.array([r[1] for r in self.slice_rows])
        return res


def _mean_field(est: FMU, decode):
    """For an estimator that writes no field (the native unit: no ``vorticity_file``), the field the
    Python unit writes — the decoder at the ensemble-mean latent state: ``decode`` (the caller's, e.g.
    :func:`orchestration.figures.mean_field_decoder`; the master reaches the units only through FMI)
    of the unit's ``xi_mean`` outputs (zero beyond the latent dimension). None when the unit writes
    its own field or no ``decode`` is given."""
    if "vorticity_file" in est.vars or decode is None:
        return None
    xi = names("xi_mean")  # the signal table's row (0 beyond latent_dim)
    return lambda: decode(np.asarray(est.real(xi), np.float64))


def _stack(a):
    return np.asarray(a, np.float32) if a else np.zeros((0, 0, 0), np.float32)


#: the least truth C_L range (max − min over the run) that a C_L RMSE is given as a percentage of
MIN_CL_RANGE = 0.01


def errors(res: CosimResult) -> dict:
    """Estimation errors over cycles 1…K: RMSE of C_L (and relative to its range), C_D, α (deg),
    α̇; share of cycles with the truth inside mean ± 2σ (C_L, α); ε = mean over snapshots of
    ‖ω_est − ω_true‖/‖ω_true‖."""
    out = {}
    sl = slice(1, None)
    for q in LOADS:
        d = res.estimate[f"{q}_mean"][sl] - res.truth[q][sl]
        out[f"rmse_{q}"] = float(np.sqrt(np.mean(d**2)))
        inside = np.abs(d) <= 2 * res.estimate[f"{q}_std"][sl]
        out[f"coverage_{q}"] = float(np.mean(inside))
    rng = float(np.ptp(res.truth["C_L"][sl]))
    out["C_L_range"] = rng  # a run whose truth C_L varies by less than MIN_CL_RANGE has no range to compare
    out["rmse_C_L_rel_range"] = out["rmse_C_L"] / rng if rng >= MIN_CL_RANGE else float("nan")
    out["rmse_alpha_deg"] = math.degrees(out["rmse_alpha"])
    eps = []
    for tf, ef in zip(res.true_fields, res.est_fields, strict=True):
        if np.isfinite(ef).all() and np.linalg.norm(tf) > 0:
            eps.append(float(np.linalg.norm(ef - tf) / np.linalg.norm(tf)))
    out["epsilon"] = float(np.mean(eps)) if eps else float("nan")
    out.update(calibration(res))
    return out


def calibration(res: CosimResult) -> dict:
    """Per quantity, over cycles 1…K and over the gust window (``orchestration.scores``): coverage at
    ±1σ/±2σ, spread–skill ratio, CRPS, PIT histogram; keys ``cal_<q>`` and ``cal_gust_<q>``."""
    from .scores import finish, gust_window, sums

    t = np.asarray(res.t)[1:]
    win = gust_window(t, float(res.case.t0))
    out = {}
    for q in LOADS:
        m, s, x = (np.asarray(a)[1:] for a in (res.estimate[f"{q}_mean"], res.estimate[f"{q}_std"], res.truth[q]))
        out[f"cal_{q}"] = finish(sums(m, s, x))
        out[f"cal_gust_{q}"] = finish(sums(m[win], s[win], x[win]))
    return out
