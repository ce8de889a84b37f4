"""FMI 2 co-simulation slave of the latent EnKF (pythonfmu).

Maps FMI variables onto :class:`estimator_fmu.fmu.session.OnlineEstimator`: parameters →
:class:`EstimatorSettings` and the model artifact (``model_path``; empty: the artifact bundled
as ``resources/model``), loaded at fmi2ExitInitializationMode; one ``fmi2DoStep`` = one
forecast–analysis cycle with the inputs ``Cp[1]``…``Cp[11]`` (physical Cp; NaN: that sensor is
missing in this cycle) and, when the ``slices`` parameter names vertical vorticity slices, the
inputs ``omega_slice[j,i]`` (physical vorticity of slice j at crop row i; NaN: missing). The
step must equal the model's forecast Δt (``model_dt``). A named
error (missing model, bad parameter, divergence) is logged with status fmi2Error and the call returns
fmi2Error (through the build's status shim); nothing raises through pythonfmu (see the solver
adapter's docstring for why).
"""

from __future__ import annotations

import json
import os
import traceback
from pathlib import Path

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

N_SENSORS = 11
N_LATENT_MAX = 16  # latent outputs declared (the model description is fixed at build time)
N_SLICES_MAX = 3  # slice inputs declared: the paper's three slices (solver_fmu.cases.SLICE_X)
N_SLICE_ROWS = 120  # rows per slice declared: the paper crop's 120 y nodes (rows beyond crop_ny ignored)
PAR, CALC, INP, OUT = (Fmi2Causality.parameter, Fmi2Causality.calculatedParameter, Fmi2Causality.input,
                       Fmi2Causality.output)
INSTANTIATED, INITIALISING, STEPPING, TERMINATED, FAILED = ("instantiated", "initialisation mode",
                                                          "step mode", "terminated", "failed")
QUANTITIES = (("C_L", "1", "lift coefficient"), ("C_D", "1", "drag coefficient"),
              ("alpha", "rad", "angle of attack"), ("alpha_dot", "rad U_inf/c", "pitch rate"))


class LatentGustEstimator(Fmi2Slave):
    author = "LatentGust"
    description = ("Latent-space stochastic EnKF (estimator_fmu): surface pressure in, loads, kinematics and "
                   "latent state out (mean and standard deviation). Time in c/U_inf, angles in rad.")
    units: dict[str, str] = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._state = INSTANTIATED
        self._est = None
        self._p = dict(model_path="", ensemble_size=200, variant="auto", noise_variance_cp=1e-4, inflation=1.0,
                       seed=0, initial_bias=0.01, initial_variance=1e-4, initial_latent="", vorticity_file="",
                       vorticity_std_file="", vorticity_every=1, model_error=True, slices="none",
                       noise_variance_vorticity=1e-1, piv_file="", process_noise_variance=0.0)
        self._p.update(ROBUST_DEFAULTS)
        self._cp_in = np.zeros(N_SENSORS)
        self._slice_in = np.full((N_SLICES_MAX, N_SLICE_ROWS), np.nan)
        self._o = dict(C_L=(0.0, 0.0), C_D=(0.0, 0.0), alpha=(0.0, 0.0), alpha_dot=(0.0, 0.0),
                       Cp=(np.zeros(N_SENSORS), np.zeros(N_SENSORS)),
                       xi=(np.zeros(N_LATENT_MAX), np.zeros(N_LATENT_MAX)), spread=0.0)
        self._health = dict(innovation_rms=0.0, n_assimilated=0, cycle=0, n_rejected=0, rejected_total=0,
                            ensemble_status=0, prior_inflation=1.0)
        self._card = dict(latent_dim=0, model_dt=0.0, card_digest="", card_summary="", n_slices=0,
                          slice_x=np.full(N_SLICES_MAX, np.nan), slice_node_x=np.full(N_SLICES_MAX, np.nan))

        def par(name, cls, desc, unit="1"):
            self._reg(cls(name, causality=PAR, variability=Fmi2Variability.fixed, description=desc,
                          getter=lambda: self._p[name], setter=lambda v: self._set_parameter(name, v)), unit)

        par("model_path", String, "model artifact folder (card.json + weights.safetensors); empty: the bundled "
            "resources/model")
        par("ensemble_size", Integer, "ensemble size M")
        par("variant", String, "analysis: 'auto' (sEnKF if d <= M else ES-EnKF), 'senkf' or 'es'")
        par("noise_variance_cp", Real, "observation-noise variance of each Cp sensor, in the model's normalised "
            "Cp units ((Cp - mean)/std with the card's constants; physical variance = value * std^2)")
        par("model_error", Boolean, "add the card's per-sensor representation error of the pressure head "
            "(observation_error.cp_variance, normalised Cp units) to noise_variance_cp (default true)")
        par("process_noise_variance", Real, "process noise Q = value * I per forecast step (normalised latent units); "
            "0 (default): the card's Q (process_noise.Q, estimated on the validation split)")
        par("inflation", Real, "multiplicative inflation of the analysis anomalies (1: none)")
        par("seed", Integer, "seed of the filter's random generator (initial ensemble, perturbations)")
        par("initial_bias", Real, "bias added to every component of the initial latent mean (normalised units)")
        par("initial_variance", Real, "variance of the initial ensemble about its mean (normalised units)")
        par("initial_latent", String, "initial latent mean as a JSON list of latent_dim numbers; empty: the "
            "card's encoded steady undisturbed state")
        par("vorticity_file", String, "file the decoded mean vorticity (.npy float32 (ny, nx), physical) is "
            "written to, atomically; empty: not written")
        par("vorticity_std_file", String, "file the ensemble standard deviation of the decoded vorticity (.npy "
            "float32 (ny, nx), physical; M decoder evaluations) is written to with the mean, atomically; empty: not "
            "written")
        par("vorticity_every", Integer, "write the decoded vorticity every N cycles")
        par("slices", String, f"vertical vorticity slices assimilated besides the pressure: 'none' (or empty), or a "
            f"JSON list of up to {N_SLICES_MAX} x positions in c, e.g. '[-0.3]' or '[-0.3, 0.5, 1.1]' (the paper's); "
            "slice j reads the inputs omega_slice[j,*] and is the crop column nearest to its x")
        par("noise_variance_vorticity", Real, "observation-noise variance of each slice (or PIV) node, in the "
            "model's normalised vorticity units (omega / the card's vorticity scale; physical variance = value * "
            "scale^2)")
        par("piv_file", String, "PIV: file (.npy float64 or float32 (crop_ny, crop_nx), physical vorticity on the "
            "card's crop nodes, NaN where not measured: body, shadow) the master writes before every doStep; the "
            "field is assimilated besides the pressure; empty: no PIV (not with slices)")
        _robust_parameters(par)
        for i in range(N_SENSORS):
            self._reg(Real(f"Cp[{i + 1}]", causality=INP, start=0.0,
                           getter=lambda i=i: self._cp_in[i], setter=lambda v, i=i: self._set_cp(i, v),
                           description=f"measured pressure coefficient at sensor {i + 1} (paper numbering); "
                                       "NaN: missing in this cycle"), "1")
        for j in range(N_SLICES_MAX):
            for i in range(N_SLICE_ROWS):
                self._reg(Real(f"omega_slice[{j + 1},{i + 1}]", causality=INP, start=np.nan,
                               getter=lambda j=j, i=i: self._slice_in[j, i],
                               setter=lambda v, j=j, i=i: self._set_slice(j, i, v),
                               description=f"measured vorticity on slice {j + 1} (x = slice_x[{j + 1}]) at crop row "
                                           f"{i + 1} (y = crop y_min + {i} dx); NaN: missing; ignored beyond "
                                           "n_slices or crop_ny"), "U_inf/c")

        def out(name, unit, desc, get, cls=Real):
            self._reg(cls(name, causality=OUT, variability=Fmi2Variability.discrete, initial=Fmi2Initial.exact,
                          start=0, description=desc, getter=get), unit)

        for q, unit, desc in QUANTITIES:
            out(f"{q}_mean", unit, f"estimated {desc}: ensemble mean", lambda q=q: self._o[q][0])
            out(f"{q}_std", unit, f"estimated {desc}: ensemble standard deviation", lambda q=q: self._o[q][1])
        for i in range(N_SENSORS):
            out(f"Cp_mean[{i + 1}]", "1", f"estimated Cp at sensor {i + 1}: mean", lambda i=i: self._o["Cp"][0][i])
            out(f"Cp_std[{i + 1}]", "1", f"estimated Cp at sensor {i + 1}: std", lambda i=i: self._o["Cp"][1][i])
        for i in range(N_LATENT_MAX):
            out(f"xi_mean[{i + 1}]", "1", f"latent state component {i + 1} (normalised; 0 beyond latent_dim)",
                lambda i=i: self._o["xi"][0][i])
            out(f"xi_std[{i + 1}]", "1", f"latent state component {i + 1}: std", lambda i=i: self._o["xi"][1][i])
        out("innovation_rms", "1", "health: RMS of the whitened innovation (y - mean h(E_forecast)) over the "
            "assimilated sensors (NaN if none)", lambda: self._health["innovation_rms"])
        out("spread", "1", "health: RMS ensemble standard deviation of the latent state",
            lambda: self._o["spread"])
        out("n_assimilated", "1", "health: observation components assimilated in the last cycle (Cp sensors and "
            "slice nodes)",
            lambda: self._health["n_assimilated"], Integer)
        out("cycle", "1", "forecast-analysis cycles done", lambda: self._health["cycle"], Integer)
        out("n_rejected", "1", "health: readings dropped in the last cycle (innovation gate, stuck sensor); each "
            "such cycle also returns fmi2Warning with the reason logged",
            lambda: self._health["n_rejected"], Integer)
        out("rejected_total", "1", "health: readings dropped since the start", lambda: self._health["rejected_total"],
            Integer)
        out("ensemble_status", "1", "health: 0 ok, 1 collapsed ensemble (latent spread below collapse_fraction * "
            "sqrt(mean diag Q); fmi2Warning); a non-finite ensemble is fmi2Error",
            lambda: self._health["ensemble_status"], Integer)
        out("prior_inflation", "1", "health: the adaptive inflation factor of the last analysis (1: none)",
            lambda: self._health["prior_inflation"])

        def calc(name, cls, desc, unit="1"):
            self._reg(cls(name, causality=CALC, variability=Fmi2Variability.fixed, initial=Fmi2Initial.calculated,
                          description=desc, getter=lambda: self._card[name]), unit)

        calc("latent_dim", Integer, "latent dimension n of the model")
        calc("model_dt", Real, "the model's forecast step: the communication step to use", "c/U_inf")
        calc("card_digest", String, "sha256 (16 hex digits) of the model card")
        calc("card_summary", String, "JSON: the card's reynolds, dx, domain, wake, crop, crop_nx, crop_ny, crop_x, "
             "crop_y, pivot, sensor_fraction, dt, name, cp_std, vorticity_scale (what a master checks against the "
             "solver and builds its sensors from)")
        calc("n_slices", Integer, "number of vorticity slices assimilated (the slices parameter)")
        for j in range(N_SLICES_MAX):
            self._reg(Real(f"slice_x[{j + 1}]", causality=CALC, variability=Fmi2Variability.fixed,
                           initial=Fmi2Initial.calculated, getter=lambda j=j: self._card["slice_x"][j],
                           description=f"x of assimilated slice {j + 1} (the slices parameter; NaN beyond n_slices)"),
                      "c")
            self._reg(Real(f"slice_node_x[{j + 1}]", causality=CALC, variability=Fmi2Variability.fixed,
                           initial=Fmi2Initial.calculated, getter=lambda j=j: self._card["slice_node_x"][j],
                           description=f"x of the card's crop column slice {j + 1} reads "
                                       "(estimator_fmu.observations.slice_mask; NaN beyond n_slices)"), "c")

    # -- variables ------------------------------------------------------------------------
    def _reg(self, var, unit: str) -> None:
        self.register_variable(var, nested=False)
        type(self).units[var.name] = unit

    def _set_parameter(self, key, value) -> None:
        if self._state not in (INSTANTIATED, INITIALISING):
            self._error(f"parameter {key!r} is fixed: it can be set only before "
                        f"fmi2ExitInitializationMode (state: {self._state}); value {value!r} ignored")
            return
        self._p[key] = value

    def _set_cp(self, i: int, value) -> None:
        self._cp_in[i] = float(value)

    def _set_slice(self, j: int, i: int, value) -> None:
        self._slice_in[j, i] = float(value)

    def _error(self, msg: str) -> bool:
        self.log(msg, Fmi2Status.error)
        return False

    # -- FMI calls ------------------------------------------------------------------------
    def enter_initialization_mode(self):
        if self._state != INSTANTIATED:
            self._error(f"fmi2EnterInitializationMode in state {self._state!r}: expected 'instantiated'")
            return
        self._state = INITIALISING

    def model_folder(self) -> Path:
        p = self._p["model_path"]
        if p:
            return Path(p)
        res = Path(self.resources or ".")
        return res / "model"

    def exit_initialization_mode(self):
        if self._state != INITIALISING:
            self._error(f"fmi2ExitInitializationMode in state {self._state!r}: expected initialisation mode")
            return
        try:
            self._initialise()
        except Exception as err:  # noqa: BLE001 — never raise through pythonfmu (see the module docstring)
            self._state = FAILED
            detail = "" if _named(err) else "\n" + traceback.format_exc()
            self._error(f"{type(err).__name__}: {err}{detail}")
            return
        self._state = STEPPING

    def _initialise(self) -> None:
        from estimator_fmu.artifact import load_model
        from estimator_fmu.errors import ConfigError
        from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator, card_digest, card_json

        p = self._p
        folder = self.model_folder()
        if not p["model_path"] and not (folder / "card.json").exists():
            raise ConfigError("model_path", "", "a model folder: this FMU was built without a bundled model "
                              "(resources/model), so set model_path")
        if not (isinstance(p["vorticity_every"], int) and p["vorticity_every"] >= 1):
            raise ConfigError("vorticity_every", p["vorticity_every"], "an integer ≥ 1")
        init = None
        if p["initial_latent"]:
            try:
                init = tuple(float(v) for v in json.loads(p["initial_latent"]))
            except (ValueError, TypeError) as err:
                raise ConfigError("initial_latent", p["initial_latent"], "a JSON list of numbers") from err
        slices = _parse_slices(p["slices"])
        settings = EstimatorSettings(ensemble_size=p["ensemble_size"], variant=p["variant"],
                                     noise_variance_cp=p["noise_variance_cp"], inflation=p["inflation"],
                                     seed=p["seed"], initial_bias=p["initial_bias"],
                                     initial_variance=p["initial_variance"], initial_latent=init,
                                     model_error=bool(p["model_error"]), slices=slices,
                                     noise_variance_vorticity=p["noise_variance_vorticity"],
                                     piv=bool(p["piv_file"]),
                                     process_noise_variance=(float(p["process_noise_variance"])
                                                             if p["process_noise_variance"] else None),
                                     **{k: (bool(p[k]) if isinstance(v, bool) else type(v)(p[k]))
                                        for k, v in ROBUST_DEFAULTS.items()})
        model = load_model(folder)
        if model.n > N_LATENT_MAX:
            raise ConfigError("model latent_dim", model.n, f"≤ {N_LATENT_MAX} (the FMU's latent outputs)")
        if slices and model.crop_y.size > N_SLICE_ROWS:
            raise ConfigError("model crop rows (slices)", model.crop_y.size, f"≤ {N_SLICE_ROWS} (the slice inputs)")
        self._est = OnlineEstimator(model, settings)
        k = len(slices)
        sx, nx = np.full(N_SLICES_MAX, np.nan), np.full(N_SLICES_MAX, np.nan)
        sx[:k], nx[:k] = slices, self._est.slice_node_x
        self._card.update(latent_dim=model.n, model_dt=float(model.forecast.dt), card_digest=card_digest(folder),
                          card_summary=card_json(model.card), n_slices=k, slice_x=sx, slice_node_x=nx)
        self._publish()
        self._write_vorticity()  # the prior's field at t0, as the solver writes its initial crop

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._state != STEPPING:
            return self._error(f"fmi2DoStep in state {self._state!r}: expected step mode "
                               "(after fmi2ExitInitializationMode, before fmi2Terminate)")
        dt = self._card["model_dt"]
        if abs(step_size - dt) > 1e-9 * dt:
            return self._error(f"communication step {step_size!r} differs from the model's forecast step "
                               f"model_dt = {dt!r} (one doStep is one filter cycle)")
        if np.isinf(self._cp_in).any():
            j = int(np.flatnonzero(np.isinf(self._cp_in))[0])
            return self._error(f"input Cp[{j + 1}] = {self._cp_in[j]}: expected a finite value or NaN (missing)")
        k, ny = self._card["n_slices"], self._est.model.crop_y.size
        sl = self._slice_in[:k, :ny].copy() if k else None
        if k and np.isinf(sl).any():
            j, i = (int(v) for v in np.argwhere(np.isinf(sl))[0])
            return self._error(f"input omega_slice[{j + 1},{i + 1}] = {sl[j, i]}: expected a finite value or NaN "
                               "(missing)")
        piv = None
        if self._p["piv_file"]:
            try:
                piv = np.load(self._p["piv_file"], allow_pickle=False)
            except (OSError, ValueError) as err:
                return self._error(f"piv_file {self._p['piv_file']!r}: cannot read a .npy field ({err}); the master "
                                   "writes it before every doStep")
        try:
            self._est.step(self._cp_in.copy(), sl, piv)
            for msg in self._est.messages:  # dropped readings, a collapsed ensemble: fmi2Warning
                self.log(msg, Fmi2Status.warning)
            self._publish()
            if self._est.k % self._p["vorticity_every"] == 0:
                self._write_vorticity()
        except Exception as err:  # noqa: BLE001 — every failure becomes fmi2Error, never a host crash
            self._state = FAILED
            detail = "" if _named(err) else "\n" + traceback.format_exc()
            return self._error(f"{type(err).__name__}: {err}{detail}")
        return True

    def terminate(self):
        self._state = TERMINATED

    # -- outputs --------------------------------------------------------------------------
    def _publish(self) -> None:
        s = self._est.summary()
        n = self._est.model.n
        xi_m, xi_s = np.zeros(N_LATENT_MAX), np.zeros(N_LATENT_MAX)
        xi_m[:n], xi_s[:n] = s["xi"]
        self._o = dict(s, xi=(xi_m, xi_s))
        e = self._est
        self._health.update(innovation_rms=e.innovation_rms, n_assimilated=e.n_assimilated, cycle=e.k,
                            n_rejected=e.n_rejected + e.n_stuck, rejected_total=e.rejected_total,
                            ensemble_status=e.status, prior_inflation=e.prior_inflation)

    def _write_vorticity(self) -> None:
        for key, field in (("vorticity_file", self._est.vorticity_mean),
                           ("vorticity_std_file", self._est.vorticity_std)):
            path = self._p[key]
            if not path:
                continue
            tmp = f"{path}.{os.getpid()}.{id(self)}.tmp.npy"
            np.save(tmp, field())
            os.replace(tmp, path)




#: the issue-25 parameters (bad readings, divergence, calibration): name → default (EstimatorSettings')
ROBUST_DEFAULTS = dict(innovation_gate=15.0, stuck_cycles=10, collapse_fraction=1e-3, adaptive_inflation="none",
                       inflation_variance=1e-3, predictive_error=True)


def _robust_parameters(par) -> None:
    """Declare the ROBUST_DEFAULTS parameters (equations: estimator_fmu/README.md)."""
    par("innovation_gate", Real, "reject a reading whose innovation exceeds this many predicted standard deviations "
        "sqrt(var h(E_forecast) + Sigma_y) (normalised units); it counts as missing; 0: no gate")
    par("stuck_cycles", Integer, "a reading bit-identical over this many consecutive cycles is a stuck sensor and "
        "counts as missing; 0: off")
    par("collapse_fraction", Real, "the ensemble is collapsed (fmi2Warning, ensemble_status 1) when its latent "
        "spread falls below this fraction of sqrt(mean diag Q)")
    par("adaptive_inflation", String, "'none', 'enkf_n' (finite-size EnKF-N, Bocquet 2011) or 'innovation' "
        "(inflation from the innovation statistics, Desroziers 2005 / Miyoshi 2011)")
    par("inflation_variance", Real, "'innovation': the variance allowed to the squared inflation per cycle")
    par("predictive_error", Boolean, "the reported std of C_L, C_D, alpha, alpha_dot and Cp adds the card's "
        "representation error of the head (observation_error.loads_variance, cp_variance) to the ensemble variance")


def _parse_slices(text: str) -> tuple[float, ...]:
    """The ``slices`` parameter: 'none'/'' → (); a JSON list of ≤ N_SLICES_MAX numbers → their x."""
    from estimator_fmu.errors import ConfigError

    if text.strip().lower() in ("", "none"):
        return ()
    want = f"'none' or a JSON list of at most {N_SLICES_MAX} x positions (c), e.g. '[-0.3, 0.5, 1.1]'"
    try:
        xs = json.loads(text)
    except ValueError:
        raise ConfigError("slices", text, want) from None
    if not (isinstance(xs, list) and len(xs) <= N_SLICES_MAX
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in xs)):
        raise ConfigError("slices", text, want)
    return tuple(float(v) for v in xs)


def _named(err: Exception) -> bool:
    """A package error (its message is the diagnosis) rather than a bug (show the traceback)."""
    return type(err).__module__.startswith("estimator_fmu")
