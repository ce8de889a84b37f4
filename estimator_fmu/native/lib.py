"""ctypes binding of the native core (``codegen.compile_library(..., fmi=False)``): the generated
model's forecast, loads head and Jacobian, the C analysis and a whole session, so tests and the
benchmark hold the C equal to the Python path on the same inputs."""

from __future__ import annotations

import ctypes as C
from pathlib import Path

import numpy as np

from latentgust_contract.signals import ESTIMATOR_BY_NAME

from ..errors import ConfigError

_D = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
#: a String parameter's value → the C enum: its index among the signal table's choices (as lgn_fmi2.c maps it)
VARIANTS = {c: i for i, c in enumerate(ESTIMATOR_BY_NAME["variant"].choices)}
ADAPTIVE = {c: i for i, c in enumerate(ESTIMATOR_BY_NAME["adaptive_inflation"].choices)}
N_SENSORS = 11


class Settings(C.Structure):
    _fields_ = [("M", C.c_int), ("variant", C.c_int), ("model_error", C.c_int), ("center", C.c_int),
                ("noise_variance_cp", C.c_double), ("inflation", C.c_double), ("initial_bias", C.c_double),
                ("initial_variance", C.c_double), ("process_noise_variance", C.c_double), ("seed", C.c_uint64),
                ("innovation_gate", C.c_double), ("collapse_fraction", C.c_double), ("inflation_variance", C.c_double),
                ("stuck_cycles", C.c_int), ("adaptive", C.c_int), ("predictive_error", C.c_int),
                ("recovery_ratio", C.c_double)]


class _Filter(C.Structure):  # lgn_filter
    _fields_ = [("variant", C.c_int), ("center", C.c_int), ("adaptive", C.c_int), ("inflation", C.c_double),
                ("rho2_variance", C.c_double), ("rho2", C.c_double)]


class _Session(C.Structure):  # the fields of lgn_session (lgn.h)
    _fields_ = [("m", C.c_void_p), ("s", Settings), ("n", C.c_int), ("k", C.c_int),
                *[(f, C.POINTER(C.c_double)) for f in ("E", "Ef", "Y", "L", "Z", "work", "sqrtQ")],
                ("R", C.c_double * N_SENSORS), ("load_mean", C.c_double * 4), ("load_std", C.c_double * 4),
                ("cp_mean", C.c_double * N_SENSORS), ("cp_std", C.c_double * N_SENSORS),
                ("xi_mean", C.c_double * 16), ("xi_std", C.c_double * 16), ("spread", C.c_double),
                ("innovation_rms", C.c_double), ("n_assimilated", C.c_int), ("gramian_rank", C.c_int),
                ("error", C.c_char * 256), ("n_rejected", C.c_int), ("n_stuck", C.c_int),
                ("rejected_total", C.c_int), ("status", C.c_int), ("collapsed_cycles", C.c_int),
                ("prior_inflation", C.c_double), ("n_messages", C.c_int), ("messages", (C.c_char * 256) * 4),
                ("filter", _Filter), ("spread_floor", C.c_double), ("last_y", C.c_double * N_SENSORS),
                ("same", C.c_int * N_SENSORS), ("have_last", C.c_int), ("recovery_count", C.c_int),
                ("recoveries", C.c_int), ("recovery_last", C.c_double * 2)]


#: signal-table parameter → lgn_settings field
FIELDS = {"ensemble_size": "M", "variant": "variant", "model_error": "model_error",
          "center_perturbations": "center", "noise_variance_cp": "noise_variance_cp", "inflation": "inflation",
          "initial_bias": "initial_bias", "initial_variance": "initial_variance",
          "process_noise_variance": "process_noise_variance", "seed": "seed", "innovation_gate": "innovation_gate",
          "collapse_fraction": "collapse_fraction", "inflation_variance": "inflation_variance",
          "stuck_cycles": "stuck_cycles", "adaptive_inflation": "adaptive", "predictive_error": "predictive_error",
          "recovery_ratio": "recovery_ratio"}


def _c_value(name: str, v):
    if name == "variant":
        return VARIANTS[v]
    if name == "adaptive_inflation":
        return ADAPTIVE[v]
    return int(v) if isinstance(v, bool) else v


class Core:
    """The core library of one model."""

    def __init__(self, path: str | Path):
        self.lib = lib = C.CDLL(str(path))
        lib.lgn_model_forecast.argtypes = [C.c_int, _D, _D]
        lib.lgn_model_loads.argtypes = [C.c_int, _D, _D]
        lib.lgn_model_jacobian.argtypes = [C.c_int, _D, _D]
        lib.lgn_model_gramian_rank.argtypes = [C.c_int, _D, _D, _D, C.c_double]
        lib.lgn_analysis_alloc.argtypes = [C.c_int, C.c_int, C.c_int, _D, _D, _D, _D, _D, C.c_int, C.c_int, C.c_double,
                                           C.c_int, C.c_double, C.POINTER(C.c_double), _D, C.POINTER(C.c_int),
                                           C.POINTER(C.c_int), C.POINTER(C.c_double)]
        lib.lgn_gate.argtypes = [C.c_int, C.c_int, _D, _D, _D, C.c_double, np.ctypeslib.ndpointer(np.intc)]
        lib.lgn_normals.argtypes = [C.c_uint64, C.c_uint32, C.c_uint32, C.c_size_t, _D]
        lib.lgn_philox4x32.argtypes = [C.POINTER(C.c_uint32 * 4), C.POINTER(C.c_uint32 * 2),
                                       C.POINTER(C.c_uint32 * 4)]
        lib.lgn_tanh.argtypes, lib.lgn_tanh.restype = [C.c_double], C.c_double
        lib.lgn_model_dt.restype = C.c_double
        lib.lgn_session_new.argtypes = [C.POINTER(Settings), C.c_char_p, C.c_int]
        lib.lgn_session_new.restype = C.POINTER(_Session)
        lib.lgn_session_delete.argtypes = [C.POINTER(_Session)]
        lib.lgn_session_step.argtypes = [C.POINTER(_Session), _D]
        lib.lgn_session_set_ensemble.argtypes = [C.POINTER(_Session), _D]
        self.n = lib.lgn_latent_dim()
        self.dt = lib.lgn_model_dt()

    def _E(self, E) -> np.ndarray:
        E = np.ascontiguousarray(E, np.float64)
        if E.ndim != 2 or E.shape[1] != self.n:
            raise ConfigError("E", E.shape, f"(M, {self.n})")
        return E

    def forecast(self, E) -> np.ndarray:
        E = self._E(E)
        out = np.empty_like(E)
        self.lib.lgn_model_forecast(E.shape[0], E, out)
        return out

    def loads(self, E) -> np.ndarray:
        E = self._E(E)
        out = np.empty((E.shape[0], 15))
        self.lib.lgn_model_loads(E.shape[0], E, out)
        return out

    def jacobian(self, E) -> np.ndarray:
        """(M, 11, n): the pressure head's Jacobians."""
        E = self._E(E)
        out = np.empty((E.shape[0], N_SENSORS, self.n))
        self.lib.lgn_model_jacobian(E.shape[0], E, out)
        return out

    def gramian_rank(self, E, y, R, energy: float = 0.99) -> int:
        E = self._E(E)
        return int(self.lib.lgn_model_gramian_rank(E.shape[0], E, np.ascontiguousarray(y, np.float64),
                                                   np.ascontiguousarray(R, np.float64), energy))

    def gate(self, Y, y, R, threshold: float) -> np.ndarray:
        """The innovation gate's rejected readings (bool, y's shape)."""
        Y = np.ascontiguousarray(Y, np.float64)
        bad = np.zeros(Y.shape[1], np.intc)
        self.lib.lgn_gate(Y.shape[0], Y.shape[1], Y, np.ascontiguousarray(y, np.float64),
                          np.ascontiguousarray(R, np.float64), float(threshold), bad)
        return bad.astype(bool)

    def analysis(self, E, Y, y, R, Z, variant: str = "auto", inflation: float = 1.0, center: bool = False,
                 adaptive: str = "none", rho2: float = 1.0, rho2_variance: float = 1e-3) -> tuple:
        """(Ea, d_used, variant used: 1 sEnKF, 2 ES-EnKF, 0 none, the prior inflation l, the updated ρ²);
        raises RuntimeError on a failed analysis."""
        E = np.ascontiguousarray(E, np.float64)
        M, n = E.shape
        Y, y = np.ascontiguousarray(Y, np.float64), np.ascontiguousarray(y, np.float64)
        Z = np.ascontiguousarray(Z, np.float64).reshape(-1) if np.size(Z) else np.zeros(1)
        Ea, du, vu, lu, r2 = np.empty_like(E), C.c_int(), C.c_int(), C.c_double(), C.c_double(rho2)
        rc = self.lib.lgn_analysis_alloc(M, n, y.size, E, Y, y, np.ascontiguousarray(R, np.float64), Z,
                                         VARIANTS[variant], int(center), float(inflation), ADAPTIVE[adaptive],
                                         float(rho2_variance), C.byref(r2), Ea, C.byref(du), C.byref(vu), C.byref(lu))
        if rc:
            raise RuntimeError(f"lgn_analysis returned {rc}")
        return Ea, du.value, vu.value, lu.value, r2.value

    def normals(self, seed: int, k: int, purpose: int, count: int) -> np.ndarray:
        z = np.empty(max(count, 1))
        self.lib.lgn_normals(seed, k, purpose, count, z)
        return z[:count]

    def philox(self, ctr, key) -> list[int]:
        c, k, o = (C.c_uint32 * 4)(*ctr), (C.c_uint32 * 2)(*key), (C.c_uint32 * 4)()
        self.lib.lgn_philox4x32(C.byref(c), C.byref(k), C.byref(o))
        return list(o)

    def session(self, **kw) -> Session:
        return Session(self, **kw)


class Session:
    """A C estimation run (``lgn_session``): ``step(cp)`` and the outputs as attributes."""

    def __init__(self, core: Core, **settings):
        """``settings``: the FMU's parameters by their signal-table names (the table's defaults for the others)."""
        unknown = set(settings) - set(FIELDS)
        if unknown:
            raise ConfigError("native session settings", sorted(unknown), f"names among {sorted(FIELDS)}")
        p = {name: settings.get(name, ESTIMATOR_BY_NAME[name].default) for name in FIELDS}
        self.core = core
        st = Settings(**{FIELDS[name]: _c_value(name, v) for name, v in p.items()})
        ensemble_size = p["ensemble_size"]
        err = C.create_string_buffer(256)
        self._p = core.lib.lgn_session_new(C.byref(st), err, 256)
        if not self._p:
            raise ConfigError("native session", err.value.decode(), "valid settings")
        self.M, self.n = ensemble_size, core.n

    def __del__(self):
        if getattr(self, "_p", None):
            self.core.lib.lgn_session_delete(self._p)
            self._p = None

    @property
    def s(self) -> _Session:
        return self._p.contents

    @property
    def E(self) -> np.ndarray:
        return np.ctypeslib.as_array(self.s.E, (self.M, self.n)).copy()

    @E.setter
    def E(self, value) -> None:
        self.core.lib.lgn_session_set_ensemble(self._p, np.ascontiguousarray(value, np.float64))

    def step(self, cp) -> None:
        if self.core.lib.lgn_session_step(self._p, np.ascontiguousarray(cp, np.float64)):
            raise RuntimeError(self.s.error.decode())

    def outputs(self) -> dict:
        s, n = self.s, self.n
        names = ("C_L", "C_D", "alpha", "alpha_dot")
        out = {q: (s.load_mean[i], s.load_std[i]) for i, q in enumerate(names)}
        out["Cp"] = (np.array(s.cp_mean[:]), np.array(s.cp_std[:]))
        out["xi"] = (np.array(s.xi_mean[:n]), np.array(s.xi_std[:n]))
        out.update(spread=s.spread, innovation_rms=s.innovation_rms, n_assimilated=s.n_assimilated,
                   gramian_rank=s.gramian_rank, cycle=s.k, n_rejected=s.n_rejected + s.n_stuck, n_stuck=s.n_stuck,
                   rejected_total=s.rejected_total, ensemble_status=s.status, prior_inflation=s.prior_inflation,
                   collapsed_cycles=s.collapsed_cycles, recoveries=s.recoveries)
        return out

    @property
    def messages(self) -> list[str]:
        """This cycle's warnings (what the FMU logs with fmi2Warning)."""
        s = self.s
        return [s.messages[i].value.decode() for i in range(s.n_messages)]
