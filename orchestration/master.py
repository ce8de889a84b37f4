"""The co-simulation master: solver FMU → sensor model → estimator FMU, stepped at the model's
forecast Δt, recorded. At run time it reaches both units only through FMI calls (:mod:`.fmi`).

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
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from solver_fmu.config import wake_fields, wake_parameter

from .errors import CosimError, ModelCardMismatchError, ModelNotFoundError
from .fmi import FMU
from .sensors import SensorModel
from .slices import check_slices, estimator_parameter, resolve, slice_choice, solver_slice_x, variable_names

N_SENSORS = 11
CP = [f"Cp[{i}]" for i in range(1, N_SENSORS + 1)]
LOADS = ["C_L", "C_D", "alpha", "alpha_dot"]
EST = [f"{q}_{s}" for q in LOADS for s in ("mean", "std")]
CP_EST = [f"Cp_mean[{i}]" for i in range(1, N_SENSORS + 1)] + [f"Cp_std[{i}]" for i in range(1, N_SENSORS + 1)]
HEALTH = ["innovation_rms", "spread"]


@dataclass(frozen=True)
class CosimCase:
    """One co-simulated case. Gust/ramp parameters as in the dataset (σ = σ_x = σ_y);
    ``grid`` None takes Re, Δx, domain and crop from the model card (the master then still
    checks what the solver FMU reports). ``noise_variance`` is the estimator's Σ_y and, with
    ``sensor_noise`` True, the variance of the simulated sensor noise, both in the card's
    normalised Cp units (physical σ_i = √variance · cp_std_i). ``model_error`` True (default) makes the
    estimator add the card's pressure-head representation error to its Σ_y (not to the sensors).

    ``slices``: the vorticity slices assimilated besides the pressure — 'none'/0, a count (1: x = −0.3,
    3: x = −0.3, 0.5, 1.1: the first k of the solver FMU's ``slice_x``) or a tuple of x positions
    (each one of the solver's); normalised to an int or a tuple of floats. ``slice_noise_variance``
    is the estimator's vorticity Σ_y and (with ``sensor_noise``) the simulated slice noise, in the
    card's normalised vorticity units (physical σ = √variance · vorticity_scale); the slice noise
    has its own generator (``slice_sensor_seed``), so the Cp readings do not change with slices.

    ``piv``: a PIV field of the crop assimilated besides the pressure (not with slices) — 'none',
    'full' (every crop node) or 'shadow' (the light sheet comes from ``piv_sheet``, 'above' by
    default: the body and the shadow it casts at the solver's true α are not measured). Its noise
    is ``slice_noise_variance`` (normalised vorticity; the paper's 1e−1), drawn with
    ``slice_sensor_seed``. ``pressure`` False sends no Cp to the estimator (vorticity only)."""

    name: str = "fig5"
    K: float = 1.125
    Dy: float = 0.58
    sigma: float = 0.08
    y0: float = 0.07
    t0: float = 0.5
    t_final: float = 6.0
    motion: str = "ramp"
    start: str = "steady"
    grid: dict | None = None
    noise_variance: float = 1e-4
    sensor_noise: bool = True
    sensor_bias: float = 0.0
    dropout: float = 0.0
    sensor_seed: int = 1
    ensemble_size: int = 200
    variant: str = "auto"
    inflation: float = 1.0
    filter_seed: int = 0
    initial_bias: float = 0.01
    initial_variance: float = 1e-4
    model_error: bool = True
    field_every: int = 5
    field_std: bool = False  # also record the ensemble std of the decoded vorticity (M decodes per snapshot)
    substeps: int = 0
    order: str = "gauss-seidel"
    solver_parameters: dict = field(default_factory=dict)
    slices: int | tuple[float, ...] | str = 0
    slice_noise_variance: float = 1e-1
    slice_sensor_seed: int = 2
    piv: str = "none"
    piv_sheet: str = "above"
    pressure: bool = True
    process_noise_variance: float = 0.0  # 0: the card's Q; v > 0: Q = v·I (the shadow study's 1e−2)

    def __post_init__(self) -> None:
        object.__setattr__(self, "slices", slice_choice(self.slices))
        v = self.slice_noise_variance
        if not (isinstance(v, float | int) and math.isfinite(v) and v > 0):
            raise CosimError(f"slice_noise_variance = {v!r}: expected a positive variance")
        v = self.process_noise_variance
        if not (isinstance(v, float | int) and math.isfinite(v) and v >= 0):
            raise CosimError(f"process_noise_variance = {v!r}: expected 0 (the card's Q) or a positive variance")
        if self.piv not in ("none", "full", "shadow"):
            raise CosimError(f"piv = {self.piv!r}: expected 'none', 'full' or 'shadow'")
        if self.piv_sheet not in ("above", "below"):
            raise CosimError(f"piv_sheet = {self.piv_sheet!r}: expected 'above' or 'below'")
        if self.piv != "none" and self.slices not in (0, ()):
            raise CosimError(f"piv = {self.piv!r} with slices = {self.slices!r}: a PIV field holds the slices; "
                             "choose one")
        if self.piv != "none" and self.order != "gauss-seidel":
            raise CosimError("piv: the PIV field is exchanged through a file after the solver's step; use "
                             "order = 'gauss-seidel'")
        if not isinstance(self.pressure, bool) or (not self.pressure and self.piv == "none" and
                                                   self.slices in (0, ())):
            raise CosimError(f"pressure = {self.pressure!r}: expected True, or False with PIV or slices "
                             "(something must be observed)")
        if self.order not in ("gauss-seidel", "jacobi"):
            raise CosimError(f"order = {self.order!r}: expected 'gauss-seidel' or 'jacobi'")
        if not (math.isfinite(self.t_final) and self.t_final > 0):
            raise CosimError(f"t_final = {self.t_final!r}: expected a positive duration")
        if not (isinstance(self.field_every, int) and self.field_every >= 1):
            raise CosimError(f"field_every = {self.field_every!r}: expected an integer ≥ 1")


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
    card: dict
    card_digest: str
    case: CosimCase
    timings: dict = field(default_factory=dict)
    std_fields: np.ndarray | None = None  # (S, ny, nx) ensemble std of the decoded vorticity (case.field_std)
    slice_x: tuple[float, ...] = ()       # x of the assimilated slices (empty: pressure only)
    slice_truth: np.ndarray | None = None     # (K+1, k, ny) solver vorticity on the slices
    slice_readings: np.ndarray | None = None  # (K+1, k, ny) sensor readings; row 0 NaN


def check_against_card(solver: FMU, card: dict) -> None:
    """Compare the solver FMU's Re, Δx, crop (extent and shape) and sensor fractions with the
    card's (after both are initialised); raise :class:`ModelCardMismatchError` listing all."""
    bad = []

    def cmp(label, got, want, tol=1e-9):
        got, want = np.atleast_1d(np.asarray(got, float)), np.atleast_1d(np.asarray(want, float))
        if got.shape != want.shape or not np.allclose(got, want, rtol=0, atol=tol):
            bad.append(f"{label}: solver {got.tolist()} vs card {want.tolist()}")

    cmp("reynolds", solver.real(["reynolds"]), card["reynolds"])
    cmp("dx", solver.real(["dx"]), card["dx"], 1e-12)
    cmp("crop", solver.real([f"crop[{i}]" for i in range(1, 5)]), card["crop"])
    got_wake = wake_fields(solver.string("wake"))
    if got_wake != card.get("wake"):
        bad.append(f"wake: solver {got_wake} vs card {card.get('wake')} (None: vorticity dropped at the edge)")
    cmp("crop shape (ny, nx)", solver.integer(["crop_ny", "crop_nx"]), [card["crop_ny"], card["crop_nx"]], 0)
    cmp("sensor_fraction", solver.real([f"sensor_fraction[{i}]" for i in range(1, N_SENSORS + 1)]),
        card["sensor_fraction"], 1e-9)
    if bad:
        raise ModelCardMismatchError(bad)


def solver_parameters(case: CosimCase, card: dict, h: float, crop_file: str) -> dict:
    g = case.grid or {"reynolds": card["reynolds"], "dx": card["dx"], "domain": card["domain"], "crop": card["crop"],
                      "wake": card.get("wake")}
    p = {"reynolds": float(g["reynolds"]), "dx": float(g["dx"]), "wake": wake_parameter(g.get("wake")),
         "motion": case.motion, "K": case.K,
         "gust": True, "gust_Dy": case.Dy, "gust_sigma": case.sigma, "gust_y0": case.y0, "gust_t0": case.t0,
         "start": case.start, "communication_step": h, "substeps": case.substeps, "crop_file": crop_file,
         "crop_every": 1 if case.piv != "none" else case.field_every, "slices_enabled": case.slices not in (0, ())}
    p.update({f"domain[{i + 1}]": float(v) for i, v in enumerate(g["domain"])})
    p.update({f"crop[{i + 1}]": float(v) for i, v in enumerate(g["crop"])})
    p.update(case.solver_parameters)
    return p


def run(solver_fmu: str | Path, estimator_fmu: str | Path, case: CosimCase, model_path: str | Path | None = None,
        recorder=None, workdir: str | Path | None = None, progress=None, *, slices=None) -> CosimResult:
    """Co-simulate ``case``; ``model_path`` None uses the model bundled in the estimator FMU.
    ``solver_fmu`` is the solver FMU's path, or a plant object with the same interface (the
    replay plant, :class:`orchestration.replay.ReplayPlant`). ``recorder`` (optional) gets
    ``begin(meta)``, ``step(...)`` and ``end()`` calls. ``slices`` (not None) replaces
    ``case.slices``: 'none', 1, 3 or a tuple of slice x (see :class:`CosimCase`)."""
    import tempfile

    if slices is not None:
        case = replace(case, slices=slices)
    if model_path is not None and not (Path(model_path) / "card.json").is_file():
        raise ModelNotFoundError(f"model artifact {model_path} not found (a folder with card.json and "
                                 "weights.safetensors)")
    slice_xs = resolve(case.slices, solver_slice_x(solver_fmu)) if case.slices not in (0, ()) else ()
    tmp = tempfile.TemporaryDirectory(prefix="cosim-") if workdir is None else None
    work = Path(workdir or tmp.name)
    work.mkdir(parents=True, exist_ok=True)
    crop_file, est_file = str(work / "truth_vorticity.npy"), str(work / "estimate_vorticity.npy")
    piv_file = str(work / "piv_reading.npy") if case.piv != "none" else ""
    std_file = str(work / "estimate_vorticity_std.npy") if case.field_std else ""
    t_wall = time.perf_counter()
    est = FMU(estimator_fmu, "estimator")
    solver = None
    ok = False
    try:
        est.initialize({"model_path": "" if model_path is None else str(Path(model_path).resolve()),
                        "ensemble_size": case.ensemble_size, "variant": case.variant,
                        "noise_variance_cp": case.noise_variance, "inflation": case.inflation,
                        "seed": case.filter_seed, "initial_bias": case.initial_bias,
                        "initial_variance": case.initial_variance, "vorticity_file": est_file,
                        "vorticity_std_file": std_file,
                        "vorticity_every": case.field_every, "slices": estimator_parameter(slice_xs),
                        "noise_variance_vorticity": case.slice_noise_variance,
                        "model_error": bool(case.model_error), "piv_file": piv_file,
                        "process_noise_variance": float(case.process_noise_variance)})
        card = json.loads(est.string("card_summary"))
        digest = est.string("card_digest")
        h = float(est.real(["model_dt"])[0])
        solver = FMU(solver_fmu, "solver") if isinstance(solver_fmu, str | Path) else solver_fmu
        t_init = time.perf_counter()
        solver.initialize(solver_parameters(case, card, h, crop_file))
        t_ready = time.perf_counter()
        check_against_card(solver, card)
        ny, ks = int(card["crop_ny"]), len(slice_xs)
        sol_sl, est_sl = variable_names(check_slices(solver, est), ny), variable_names(range(1, ks + 1), ny)
        std = np.sqrt(case.noise_variance) * np.asarray(card["cp_std"]) if case.sensor_noise else 0.0
        sensors = SensorModel(noise_std=tuple(np.broadcast_to(std, (N_SENSORS,))), bias=case.sensor_bias,
                              dropout=case.dropout, seed=case.sensor_seed)
        rng = sensors.generator()
        sl_std = math.sqrt(case.slice_noise_variance) * card["vorticity_scale"] if case.sensor_noise else 0.0
        slice_sensors = SensorModel(noise_std=sl_std, n_sensors=max(ks * ny, 1), seed=case.slice_sensor_seed)
        rng_sl = slice_sensors.generator()

        piv = PivSensor(card, case, std=sl_std) if piv_file else None

        def read_slices():
            """(truth, reading) of the slices, flat in ``sol_sl`` order; (None, None) without slices."""
            if not ks:
                return None, None
            truth = solver.real(sol_sl)
            return truth, slice_sensors.read(truth, rng_sl)
        n_steps = int(round(case.t_final / h))
        if recorder is not None:
            recorder.begin({"case": asdict(case), "card_digest": digest, "card": card, "dt": h,
                            "slice_x": list(slice_xs), "piv": case.piv})
        rows, fields = _Rows(), _Fields()
        slice_rows = []

        def sample(k: int, reading: np.ndarray, sl_truth=None, sl_reading=None, crop=None, piv_field=None) -> None:
            """One row of the record; ``crop`` is the truth crop when the caller has already read it,
            ``piv_field`` the PIV reading of this step (recorded only)."""
            sl = None if not ks else (sl_truth.reshape(ks, ny), np.full((ks, ny), np.nan) if sl_reading is None
                                      else sl_reading.reshape(ks, ny))
            if sl is not None:
                slice_rows.append(sl)
            truth = dict(zip(LOADS, solver.real(LOADS), strict=True))
            truth["Cp"] = solver.real(CP)
            e = dict(zip(EST + HEALTH, est.real(EST + HEALTH), strict=True))
            cpe = est.real(CP_EST)
            e["Cp_mean"], e["Cp_std"] = cpe[:N_SENSORS], cpe[N_SENSORS:]
            n_used, n_rej, status = est.integer(["n_assimilated", "n_rejected", "ensemble_status"])
            e.update(n_assimilated=int(n_used), n_rejected=int(n_rej), ensemble_status=int(status))  # health
            rows.add(k * h, truth, reading, e)
            snap = None
            if k % case.field_every == 0 and Path(crop_file).exists():  # both FMUs write at k = 0 too
                snap = (np.load(crop_file) if crop is None else crop,
                        np.load(est_file) if Path(est_file).exists() else None)
                fields.add(k * h, *snap, np.load(std_file) if std_file and Path(std_file).exists() else None)
            if recorder is not None:
                recorder.step(k * h, truth, reading, e, snap, slices=sl, piv=piv_field)

        sample(0, np.full(N_SENSORS, np.nan), solver.real(sol_sl) if ks else None)
        # Jacobi: every unit steps from the values of the previous point (the solver's initial
        # outputs for the first step, as libcosim transfers them after initialisation)
        previous = (sensors.read(solver.real(CP), rng), read_slices()[1]) if case.order == "jacobi" else None
        t_loop = time.perf_counter()
        for k in range(1, n_steps + 1):
            t = (k - 1) * h
            if case.order == "jacobi":
                est.set(dict(zip(CP, previous[0], strict=True)))
                if ks:
                    est.set(dict(zip(est_sl, previous[1], strict=True)))
            solver.do_step(t, h)
            reading = sensors.read(solver.real(CP), rng)
            sl_truth, sl_reading = read_slices()
            crop = piv_field = None
            if piv is not None:  # the field after the solver's step, written before the estimator's
                crop = np.load(crop_file)
                piv_field = piv.write(piv_file, crop, float(solver.real(["alpha"])[0]))
            if case.order == "gauss-seidel":
                est.set(dict(zip(CP, reading if case.pressure else np.full(N_SENSORS, np.nan), strict=True)))
                if ks:
                    est.set(dict(zip(est_sl, sl_reading, strict=True)))
            est.do_step(t, h)
            previous = (reading, sl_reading)
            sample(k, reading, sl_truth, sl_reading, crop, piv_field)
            if progress is not None:
                progress(k, n_steps)
        t_end = time.perf_counter()
        ok = True
    finally:
        if solver is not None:
            solver.close()
        est.close()
        if recorder is not None:
            recorder.end() if ok else recorder.abort()
        if tmp is not None:
            tmp.cleanup()
    timings = {"estimator_init_s": t_init - t_wall, "solver_init_s": t_ready - t_init,
               "loop_s": t_end - t_loop, "steps": n_steps, "per_step_ms": 1e3 * (t_end - t_loop) / max(n_steps, 1)}
    res = rows.result(fields, card, digest, case, timings)
    if case.field_std:
        res.std_fields = fields.stack(fields.std)
    if ks:
        res.slice_x = slice_xs
        res.slice_truth = np.array([r[0] for r in slice_rows])
        res.slice_readings = np.array([r[1] for r in slice_rows])
    return res


class PivSensor:
    """The PIV plane's reading of the truth crop: noise of std ``std`` (physical vorticity) on every
    node, NaN where nothing is measured — with ``case.piv`` 'shadow', the body and its shadow at the
    true α (``estimator_fmu.observations.piv_mask``; the outline is the solver's own NACA 0012,
    ``solver_fmu.bodies``, as the light meets the real body)."""

    def __init__(self, card: dict, case: CosimCase, std: float):
        from solver_fmu.bodies import make_body
        from solver_fmu.config import BodyConfig, MotionConfig

        # the card's crop nodes and pivot (the estimator FMU's card_summary), never re-derived
        self.x, self.y = np.asarray(card["crop_x"], float), np.asarray(card["crop_y"], float)
        self.outline = make_body(BodyConfig(), float(card["dx"])).points
        # cards older than the pivot entry were trained with the solver's default pivot
        self.pivot = tuple(card["pivot"]) if card.get("pivot") is not None else MotionConfig().pivot
        self.case, self.std = case, float(std)
        self.rng = np.random.default_rng(case.slice_sensor_seed)
        self._mask_at: tuple[float, np.ndarray] | None = None  # (α, mask): α is fixed in the shadow study

    def mask(self, alpha: float) -> np.ndarray:
        from estimator_fmu.observations import piv_mask

        if self.case.piv == "full":
            return np.ones((len(self.y), len(self.x)), bool)
        if self._mask_at is None or self._mask_at[0] != alpha:
            self._mask_at = (alpha, piv_mask(self.x, self.y, self.outline, self.pivot, alpha, self.case.piv_sheet))
        return self._mask_at[1]

    def write(self, path: str, truth: np.ndarray, alpha: float) -> np.ndarray:
        """Write the reading of ``truth`` to ``path`` (``.npy``, atomically) and return it."""
        from solver_fmu.files import atomic_path

        truth = np.asarray(truth, np.float64)
        if truth.shape != (len(self.y), len(self.x)):
            raise CosimError(f"PIV: the solver's crop is {truth.shape}, the card's {(len(self.y), len(self.x))}")
        f = truth + self.std * self.rng.standard_normal(truth.shape)
        m = self.mask(alpha)
        f[~m] = np.nan
        with atomic_path(path) as tmp:
            np.save(tmp, f)
        return f


class _Rows:
    def __init__(self):
        self.t, self.truth, self.readings, self.est = [], [], [], []

    def add(self, t, truth, reading, est):
        self.t.append(t)
        self.truth.append(truth)
        self.readings.append(np.asarray(reading, float))
        self.est.append(est)

    def result(self, fields, card, digest, case, timings) -> CosimResult:
        truth = {q: np.array([r[q] for r in self.truth]) for q in self.truth[0]}
        est = {q: np.array([r[q] for r in self.est]) for q in self.est[0]}
        return CosimResult(np.asarray(self.t), truth, np.asarray(self.readings), est, np.asarray(fields.t),
                           fields.stack(fields.true), fields.stack(fields.est), list(card["crop"]), card, digest,
                           case, timings)


class _Fields:
    def __init__(self):
        self.t, self.true, self.est, self.std = [], [], [], []

    def add(self, t, true, est, std=None):
        self.t.append(t)
        self.true.append(true)
        self.est.append(est if est is not None else np.full_like(true, np.nan))
        self.std.append(std if std is not None else np.full_like(true, np.nan))

    @staticmethod
    def stack(a):
        return np.asarray(a, np.float32) if a else np.zeros((0, 0, 0), np.float32)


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
    rng = float(np.ptp(res.truth["C_L"][sl])) or 1.0
    out["rmse_C_L_rel_range"] = out["rmse_C_L"] / rng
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
