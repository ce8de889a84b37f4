"""The one table of FMI signals: every variable of both FMUs with its causality, variability,
unit, description, default and range.

Each row is a :class:`Signal` (a frozen dataclass; the tables are tuples of them, so any tool can
read them from Python — the FMU adapters register their variables from them, the master takes its
name lists, the recorder its channel fields, the command line its flags, and a native unit its C
variable table). A row with ``dims`` stands for the elements ``name[i]`` (or ``name[j,i]``),
1-based, row-major; ``{i}``/``{j}`` in its description are the element's indices.

``case`` names the :class:`~latentgust_contract.case.CosimCase` field that sets an estimator
parameter (the master's start values come from it), ``flag`` the command-line flag of
``latentgust cosim``/``replay``/``experiments`` (``flags`` builds them), ``setting`` the
:class:`~latentgust_contract.settings.EstimatorSettings` field, ``filter`` the
:class:`estimator_fmu.filters.EnKF` argument it is passed to. A new estimator option is one row
here (with ``case``, ``setting``, ``filter`` and ``flag``) and its use in the filter: the settings,
the case, the FMU variable, the master's start value and the flag follow from the row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ContractError

#: sizes fixed at build time (the model descriptions declare this many elements)
N_SENSORS = 11
N_LATENT_MAX = 16  # latent outputs of the estimator (0 beyond latent_dim)
N_SLICES = 3  # the solver's vertical vorticity slices (solver_fmu.cases.SLICE_X) = the estimator's slice inputs
N_SLICE_ROWS = 120  # rows per slice: the paper crop's 120 y nodes (rows beyond crop_ny are NaN / ignored)
INT32_MAX = 2**31 - 1  # FMI Integer is a 32-bit int
#: the Python type of each FMI type
PY_TYPE = {"Real": float, "Integer": int, "Boolean": bool, "String": str}

#: causality / variability spellings of FMI 2.0
PARAMETER, CALCULATED, INPUT, OUTPUT, LOCAL = "parameter", "calculatedParameter", "input", "output", "local"
FIXED, DISCRETE, CONTINUOUS, CONSTANT = "fixed", "discrete", "continuous", "constant"


@dataclass(frozen=True)
class Range:
    """Allowed values of a number: ``lo``…``hi`` (None: unbounded), each end open or closed."""

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False

    def contains(self, v: float) -> bool:
        if not math.isfinite(v):
            return False
        if self.lo is not None and (v <= self.lo if self.open_lo else v < self.lo):
            return False
        return not (self.hi is not None and (v >= self.hi if self.open_hi else v > self.hi))

    def text(self, integer: bool = False) -> str:
        kind = "an integer" if integer else "a finite number"

        def num(v: float) -> str:  # an integer bound exactly (2147483647, not 2.14748e+09)
            return str(int(v)) if integer and float(v).is_integer() else f"{v:g}"

        if self.lo is None and self.hi is None:
            return kind
        if self.hi is None:
            return f"{kind} {'>' if self.open_lo else '≥'} {num(self.lo)}"
        lo = "(" if self.open_lo else "["
        hi = ")" if self.open_hi else "]"
        return f"{kind} in {lo}{num(self.lo)}, {num(self.hi)}{hi}"


POSITIVE = Range(0.0, None, open_lo=True)
NONNEGATIVE = Range(0.0, None)


@dataclass(frozen=True)
class Signal:
    """One FMI variable (or an array of them, ``dims``)."""

    name: str
    type: str  # "Real" | "Integer" | "Boolean" | "String"
    causality: str
    variability: str
    unit: str = "1"
    description: str = ""
    default: object = None  # start value (parameters, inputs, outputs, constants)
    range: Range | None = None  # numbers: the allowed values
    choices: tuple[str, ...] | None = None  # strings: the allowed values (None: any)
    dims: tuple[int, ...] = ()
    case: str | None = None  # the CosimCase field that sets it (estimator parameters)
    setting: str | None = None  # the EstimatorSettings field it becomes
    flag: str | None = None  # command-line flag
    filter: str | None = None  # the estimator_fmu.filters.EnKF argument the setting is passed to

    def __post_init__(self) -> None:
        if self.type not in ("Real", "Integer", "Boolean", "String"):
            raise ContractError(f"signal {self.name}: type", self.type, "Real, Integer, Boolean or String")
        if self.causality not in (PARAMETER, CALCULATED, INPUT, OUTPUT, LOCAL):
            raise ContractError(f"signal {self.name}: causality", self.causality, "an FMI 2 causality")

    @property
    def names(self) -> tuple[str, ...]:
        """The FMI variable names, 1-based, row-major (one name when ``dims`` is empty)."""
        if not self.dims:
            return (self.name,)
        if len(self.dims) == 1:
            return tuple(f"{self.name}[{i}]" for i in range(1, self.dims[0] + 1))
        return tuple(f"{self.name}[{j},{i}]" for j in range(1, self.dims[0] + 1) for i in range(1, self.dims[1] + 1))

    def element_description(self, index: tuple[int, ...]) -> str:
        """The description of element ``index`` (1-based)."""
        if not index:
            return self.description
        keys = {"i": index[-1], "j": index[0]} if len(index) == 2 else {"i": index[0]}
        return self.description.format(**keys)

    def check(self, value, argument: str | None = None):
        """``value`` if it is a valid value of this parameter, else :class:`ContractError`."""
        arg = argument or self.name
        if self.type == "Boolean":
            if not isinstance(value, bool):
                raise ContractError(arg, value, "True or False")
        elif self.type == "String":
            if not isinstance(value, str) or (self.choices is not None and value not in self.choices):
                raise ContractError(arg, value, "a string" if self.choices is None else f"one of {list(self.choices)}")
        elif self.type == "Integer":
            rng = self.range or Range()
            if isinstance(value, bool) or not isinstance(value, int) or not rng.contains(value):
                raise ContractError(arg, value, rng.text(integer=True))
        else:
            rng = self.range or Range()
            if isinstance(value, bool) or not isinstance(value, float | int) or not rng.contains(float(value)):
                raise ContractError(arg, value, rng.text())
        return value


def _p(name, type_, unit, desc, default, **kw) -> Signal:
    return Signal(name, type_, PARAMETER, FIXED, unit, desc, default, **kw)


def _out(name, type_, unit, desc, variability=DISCRETE, default=0, **kw) -> Signal:
    return Signal(name, type_, OUTPUT, variability, unit, desc, default, **kw)


def _calc(name, type_, unit, desc, **kw) -> Signal:
    return Signal(name, type_, CALCULATED, FIXED, unit, desc, **kw)


_CP_SIDE = "1–5 suction side from near the TE, 6 leading edge, 7–11 pressure side back to the TE"
LOADS = ("C_L", "C_D", "alpha", "alpha_dot")
#: unit and description of the loads and kinematics (solver outputs, estimated by the estimator)
QUANTITIES = {"C_L": ("1", "lift coefficient"), "C_D": ("1", "drag coefficient"),
              "alpha": ("rad", "angle of attack"), "alpha_dot": ("rad U_inf/c", "pitch rate d alpha/dt")}

SOLVER: tuple[Signal, ...] = (
    _p("reynolds", "Real", "1", "Reynolds number U_inf c / nu", 100.0, range=POSITIVE),
    _p("dx", "Real", "c", "grid spacing", 0.02, range=POSITIVE),
    _p("domain", "Real", "c", "vorticity domain edge {i} of (x_min, x_max, y_min, y_max) (inertial frame)",
       (-2.0, 4.0, -2.0, 2.0), dims=(4,)),
    _p("crop", "Real", "c", "recorded vorticity window edge {i} of (x_min, x_max, y_min, y_max) (inertial frame)",
       (-1.5, 3.3, -1.2, 1.2), dims=(4,)),
    _p("wake", "String", "1", "vorticity leaving the domain: 'buffer' (kept as coarse vortex blobs, the default), "
       "'drop' (the paper's rule) or a JSON object of solver_fmu.config.WakeConfig fields", "buffer"),
    _p("motion", "String", "1", "pitch motion: 'ramp' (Eldredge ramp, K), 'fixed' (alpha0) or 'external' "
       "(input alpha_in)", "ramp", choices=("ramp", "fixed", "external")),
    _p("alpha0", "Real", "rad", "initial angle of attack (nose up positive)", 0.0),
    _p("K", "Real", "1", "ramp pitch rate K = alpha_dot_0 c / (2 U_inf)", 0.125),
    _p("delta_alpha", "Real", "rad", "ramp amplitude", math.pi / 6),
    _p("t_ramp", "Real", "c/U_inf", "ramp start time", 1.0),
    _p("alpha_rate_bound", "Real", "rad U_inf/c", "bound on |d alpha/dt| of the external input (sets the time step)",
       2.5, range=POSITIVE),
    _p("gust", "Boolean", "1", "Gaussian body-force gust on", True),
    _p("gust_Dx", "Real", "1", "gust impulse D_x", 2.0),
    _p("gust_Dy", "Real", "1", "gust impulse D_y", 0.0),
    _p("gust_sigma", "Real", "c", "gust width sigma_x = sigma_y", 0.1, range=POSITIVE),
    _p("gust_sigma_t", "Real", "c/U_inf", "gust duration sigma_t", 0.1, range=POSITIVE),
    _p("gust_x0", "Real", "c", "gust centre x0", -0.8),
    _p("gust_y0", "Real", "c", "gust centre y0", 0.0),
    _p("gust_t0", "Real", "c/U_inf", "gust centre time t0", 1.0),
    _p("start", "String", "1", "'steady' (steady precursor flow at alpha0, cached) or 'rest'", "steady",
       choices=("steady", "rest")),
    _p("precursor_time", "Real", "c/U_inf", "duration of the steady precursor run", 20.0, range=NONNEGATIVE),
    _p("communication_step", "Real", "c/U_inf", "the master's communication step h (every doStep must use it)",
       0.024, range=Range(0.0, 1.0, open_lo=True)),
    _p("substeps", "Integer", "1", "solver steps per communication step (0: adaptive, Δt = h/k chosen per step by "
       "solver_fmu.timestep)", 0, range=Range(0, 100000)),
    _p("cfl", "Real", "1", "CFL number of the automatic substep choice", 1.0, range=POSITIVE),
    _p("crop_file", "String", "1", "file the vorticity crop is written to (.npy float32 (ny, nx), atomic replace), "
       "in an existing, writable folder (checked at initialisation); empty: not written", ""),
    _p("crop_every", "Integer", "1", "write the crop every N communication steps (and after initialisation)", 1,
       range=Range(1, None)),
    _p("slices_enabled", "Boolean", "1", f"output the vorticity on the vertical slices slice_x[1..{N_SLICES}] "
       "(omega_slice[j,i]); false: those outputs are NaN", False),
    Signal("alpha_in", "Real", INPUT, CONTINUOUS, "rad", "angle of attack commanded for the END of the next step "
           "(motion='external'); alpha moves linearly from its current value over the step", 0.0),
    _out("Cp", "Real", "1", "pressure coefficient at sensor {i} (" + _CP_SIDE + ")", CONTINUOUS, 0.0,
         dims=(N_SENSORS,)),
    *(_out(q, "Real", u, d, CONTINUOUS, 0.0) for q, (u, d) in QUANTITIES.items()),
    _out("omega_slice", "Real", "U_inf/c", "vorticity on slice {j} (x = slice_x[{j}]: the crop column "
         "slice_node_x[{j}]) at crop row {i} (y = crop y_min + ({i} - 1) dx); NaN if slices_enabled is false or "
         "beyond crop_ny", CONTINUOUS, math.nan, dims=(N_SLICES, N_SLICE_ROWS)),
    _calc("dt_solver", "Real", "c/U_inf", "the first solver step (communication_step / k; adaptive unless substeps "
          "is set)"),
    _calc("wake_config", "String", "1", "JSON of the wake rule the solver runs with: the WakeConfig fields, null when "
          "vorticity is dropped at the edge (the form of a model card's grid.wake)"),
    _calc("crop_nx", "Integer", "1", "crop columns (x)"),
    _calc("crop_ny", "Integer", "1", "crop rows (y)"),
    _calc("sensor_fraction", "Real", "1", "arc-length fraction of sensor {i} from the TE over the upper side",
          dims=(N_SENSORS,)),
    Signal("slice_x", "Real", LOCAL, CONSTANT, "c", "x of vertical vorticity slice {i} (solver_fmu.cases.SLICE_X; a "
           "constant of the model description, readable before instantiation)", dims=(N_SLICES,)),
    _calc("slice_node_x", "Real", "c", "x of the crop column slice {i} reads (the crop node nearest to slice_x, "
          "latentgust_contract.geometry.nearest_column); NaN if slices are disabled", dims=(N_SLICES,)),
)

ESTIMATOR: tuple[Signal, ...] = (
    _p("model_path", "String", "1", "model artifact folder (card.json + weights.safetensors); empty: the bundled "
       "resources/model", ""),
    _p("ensemble_size", "Integer", "1", "ensemble size M", 200, range=Range(2, 10000), case="ensemble_size",
       setting="ensemble_size", flag="--ensemble"),
    _p("variant", "String", "1", "analysis: 'auto' (sEnKF if d <= M else ES-EnKF), 'senkf' or 'es'", "auto",
       choices=("auto", "senkf", "es"), case="variant", setting="variant"),
    _p("noise_variance_cp", "Real", "1", "observation-noise variance of each Cp sensor, in the model's normalised Cp "
       "units ((Cp - mean)/std with the card's constants; physical variance = value * std^2)", 1e-4, range=POSITIVE,
       case="noise_variance", setting="noise_variance_cp", flag="--noise-variance"),
    _p("model_error", "Boolean", "1", "add the card's per-sensor representation error of the pressure head "
       "(observation_error.cp_variance, normalised Cp units) to noise_variance_cp", True,
       case="model_error", setting="model_error", flag="--model-error"),
    _p("process_noise_variance", "Real", "1", "process noise Q = value * I per forecast step (normalised latent "
       "units); 0 (default): the card's Q (process_noise.Q, estimated on the validation split)", 0.0,
       range=NONNEGATIVE, case="process_noise_variance", setting="process_noise_variance"),
    _p("inflation", "Real", "1", "multiplicative inflation of the analysis anomalies (1: none)", 1.0, range=POSITIVE,
       case="inflation", setting="inflation", filter="inflation"),
    _p("center_perturbations", "Boolean", "1", "centre the observation perturbations of each analysis on their "
       "ensemble mean and rescale them by sqrt(M/(M-1)) (DAPPER's PertObs; less sampling noise at small M)", False,
       case="center_perturbations", setting="center_perturbations", filter="center_perturbations",
       flag="--center-perturbations"),
    # -- bad readings, divergence, calibration (issue 25; equations in estimator_fmu/README.md) --
    _p("innovation_gate", "Real", "1", "reject a reading whose innovation exceeds this many predicted standard "
       "deviations sqrt(var h(E_forecast) + Sigma_y) (normalised units); it counts as missing; 0: no gate", 100.0,
       range=NONNEGATIVE, setting="innovation_gate"),
    _p("stuck_cycles", "Integer", "1", "a reading bit-identical over this many consecutive cycles is a stuck sensor "
       "and counts as missing; 0: off", 10, range=Range(0, None), setting="stuck_cycles"),
    _p("collapse_fraction", "Real", "1", "the ensemble is collapsed (fmi2Warning, ensemble_status 1) when its latent "
       "spread falls below this fraction of sqrt(mean diag Q), or its whitened decoded-Cp spread below it", 1e-3,
       range=NONNEGATIVE, setting="collapse_fraction"),
    _p("adaptive_inflation", "String", "1", "'none', 'enkf_n' (finite-size EnKF-N, Bocquet 2011) or 'innovation' "
       "(inflation from the innovation statistics, Desroziers 2005 / Miyoshi 2011)", "none",
       choices=("none", "enkf_n", "innovation"), setting="adaptive_inflation"),
    _p("inflation_variance", "Real", "1", "'innovation': the variance allowed to the squared inflation per cycle",
       1e-3, range=POSITIVE, setting="inflation_variance"),
    _p("predictive_error", "Boolean", "1", "the reported std of C_L, C_D, alpha, alpha_dot and Cp adds the card's "
       "representation error (observation_error.loads_variance, cp_variance) to the ensemble variance", True,
       setting="predictive_error"),
    _p("recovery_ratio", "Real", "1", "recovery from the training catalogue (estimator_fmu.recovery): every 10 "
       "cycles, move the ensemble to the catalogue states that fit the Cp reading best when they fit it this many "
       "times better than the ensemble, 3 checks in a row; 0: off (also without a catalogue in the card)", 4.0,
       range=NONNEGATIVE, setting="recovery_ratio"),
    _p("seed", "Integer", "1", "seed of the filter's random generator (initial ensemble, perturbations)", 0,
       range=Range(0, INT32_MAX), case="filter_seed", setting="seed", flag="--seed"),
    _p("initial_bias", "Real", "1", "bias added to every component of the initial latent mean (normalised units)",
       0.01, range=Range(), case="initial_bias", setting="initial_bias"),
    _p("initial_variance", "Real", "1", "variance of the initial ensemble about its mean (normalised units)", 1e-4,
       range=POSITIVE, case="initial_variance", setting="initial_variance"),
    _p("initial_latent", "String", "1", "initial latent mean as a JSON list of latent_dim numbers; empty: the card's "
       "encoded steady undisturbed state", ""),
    _p("vorticity_file", "String", "1", "file the decoded mean vorticity (.npy float32 (ny, nx), physical) is written "
       "to, atomically, in an existing, writable folder (checked at initialisation); empty: not written", ""),
    _p("vorticity_std_file", "String", "1", "file the ensemble standard deviation of the decoded vorticity (.npy "
       "float32 (ny, nx), physical; M decoder evaluations) is written to with the mean, atomically, in an "
       "existing, writable folder (checked at initialisation); empty: not written", ""),
    _p("vorticity_every", "Integer", "1", "write the decoded vorticity every N cycles", 1, range=Range(1, None),
       case="field_every", flag="--field-every"),
    _p("slices", "String", "1", f"vertical vorticity slices assimilated besides the pressure: 'none' (or empty), or a "
       f"JSON list of up to {N_SLICES} x positions in c, e.g. '[-0.3]' or '[-0.3, 0.5, 1.1]' (the paper's); slice j "
       "reads the inputs omega_slice[j,*] and is the crop column nearest to its x", "none"),
    _p("noise_variance_vorticity", "Real", "1", "observation-noise variance of each slice (or PIV) node, in the "
       "model's normalised vorticity units (omega / the card's vorticity scale; physical variance = value * scale^2)",
       1e-1, range=POSITIVE, case="slice_noise_variance", setting="noise_variance_vorticity",
       flag="--slice-noise-variance"),
    _p("piv_file", "String", "1", "PIV: file (.npy float64 or float32 (crop_ny, crop_nx), physical vorticity on the "
       "card's crop nodes, NaN where not measured: body, shadow) the master writes before every doStep; the field "
       "is assimilated besides the pressure; empty: no PIV (not with slices)", ""),
    Signal("Cp", "Real", INPUT, CONTINUOUS, "1", "measured pressure coefficient at sensor {i} (paper numbering); "
           "NaN: missing in this cycle (the start: an unconnected input is missing)", math.nan, dims=(N_SENSORS,)),
    Signal("omega_slice", "Real", INPUT, CONTINUOUS, "U_inf/c", "measured vorticity on slice {j} (x = slice_x[{j}]) "
           "at crop row {i} (y = crop y_min + ({i} - 1) dx); NaN: missing; ignored beyond n_slices or crop_ny",
           math.nan, dims=(N_SLICES, N_SLICE_ROWS)),
    *(s for q, (u, d) in QUANTITIES.items() for s in (
        _out(f"{q}_mean", "Real", u, f"estimated {d}: ensemble mean"),
        _out(f"{q}_std", "Real", u, f"estimated {d}: ensemble standard deviation"))),
    _out("Cp_mean", "Real", "1", "estimated Cp at sensor {i}: mean", dims=(N_SENSORS,)),
    _out("Cp_std", "Real", "1", "estimated Cp at sensor {i}: std", dims=(N_SENSORS,)),
    _out("xi_mean", "Real", "1", "latent state component {i} (normalised; 0 beyond latent_dim)",
         dims=(N_LATENT_MAX,)),
    _out("xi_std", "Real", "1", "latent state component {i}: std", dims=(N_LATENT_MAX,)),
    _out("innovation_rms", "Real", "1", "health: RMS of the whitened innovation (y - mean h(E_forecast)) over the "
         "assimilated sensors (NaN if none)"),
    _out("spread", "Real", "1", "health: RMS ensemble standard deviation of the latent state"),
    _out("n_assimilated", "Integer", "1", "health: observation components assimilated in the last cycle (Cp sensors "
         "and slice or PIV nodes)"),
    _out("cycle", "Integer", "1", "forecast-analysis cycles done"),
    _out("n_rejected", "Integer", "1", "health: readings dropped in the last cycle (innovation gate, stuck sensor); "
         "each such cycle returns fmi2Warning with the reason logged"),
    _out("rejected_total", "Integer", "1", "health: readings dropped by the innovation gate since the start"),
    _out("ensemble_status", "Integer", "1", "health: 0 ok, 1 collapsed ensemble (fmi2Warning); a non-finite "
         "ensemble is fmi2Error"),
    _out("prior_inflation", "Real", "1", "health: the adaptive inflation factor of the last analysis (1: none)",
         default=1.0),
    _out("recoveries", "Integer", "1", "health: times the ensemble was moved to the training catalogue since the "
         "start (recovery_ratio); each such cycle returns fmi2Warning with the misfits logged"),
    _calc("latent_dim", "Integer", "1", "latent dimension n of the model"),
    _calc("model_dt", "Real", "c/U_inf", "the model's forecast step: the communication step to use"),
    _calc("card_digest", "String", "1", "sha256 (16 hex digits) of the model card"),
    _calc("card_summary", "String", "1", "JSON of latentgust_contract.card.CardSummary: the card's grid, crop nodes, "
          "sensors, body outline, dt and normalisation scales (what a master checks against the solver and builds "
          "its sensors from)"),
    _calc("n_slices", "Integer", "1", "number of vorticity slices assimilated (the slices parameter)"),
    _calc("slice_x", "Real", "c", "x of assimilated slice {i} (the slices parameter; NaN beyond n_slices)",
          dims=(N_SLICES,)),
    _calc("slice_node_x", "Real", "c", "x of the card's crop column slice {i} reads "
          "(latentgust_contract.geometry.nearest_column; NaN beyond n_slices)", dims=(N_SLICES,)),
)


def table(signals: tuple[Signal, ...]) -> dict[str, Signal]:
    """Rows by name."""
    return {s.name: s for s in signals}


SOLVER_BY_NAME, ESTIMATOR_BY_NAME = table(SOLVER), table(ESTIMATOR)


def default(name: str, signals: tuple[Signal, ...] = ESTIMATOR):
    """The default (start value) of one parameter: the single place it is written."""
    return table(signals)[name].default


def names(*base: str, signals: tuple[Signal, ...] = ESTIMATOR) -> list[str]:
    """The FMI variable names of the given rows, in the given order."""
    t = table(signals)
    return [n for b in base for n in t[b].names]


# the master's name lists
CP = names("Cp", signals=SOLVER)
EST = [f"{q}_{s}" for q in LOADS for s in ("mean", "std")]
CP_EST = names("Cp_mean", "Cp_std")
HEALTH = ["innovation_rms", "spread"]
#: the estimator's integer health outputs (both units have them; the master records them)
HEALTH_COUNTS = ["n_assimilated", "n_rejected", "ensemble_status", "recoveries"]


def case_parameters(case) -> dict:
    """The estimator FMU's start values a :class:`CosimCase` sets (rows with ``case``)."""
    return {s.name: PY_TYPE[s.type](getattr(case, s.case)) for s in ESTIMATOR if s.case is not None}
