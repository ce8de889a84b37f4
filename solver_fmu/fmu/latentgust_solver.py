"""FMI 2 co-simulation slave of the flow solver (pythonfmu).

Maps FMI variables onto :class:`solver_fmu.Solver`: parameters → :class:`SolverConfig` (validated
at fmi2ExitInitializationMode; a :class:`ConfigError` becomes fmi2Error with its message),
``fmi2DoStep(t, h)`` → ``set_alpha_target`` (external motion) + ``advance(t + h)``, then the
diagnostics → outputs. The solver steps on the ladder Δt = communication_step / k (k chosen per
communication step by the solver's adaptive rule, or fixed by ``substeps``), so that every
communication point is a solver step. The vorticity crop goes out through the file named by
the ``crop_file`` parameter (a ``.npy`` float32 array (ny, nx), written atomically), so a master
gets the field through FMI without importing this package. With ``slices_enabled`` the FMU also
outputs the vorticity on the paper's vertical slices (``solver_fmu.cases.SLICE_X``) as the scalars
``omega_slice[j,i]`` (slice j, crop row i); disabled, those outputs exist and are NaN. Errors
never raise out of an FMI call: pythonfmu 0.7 turns an exception into fmi2Fatal and its exception
path corrupts reference counts (a later garbage collection crashed the host); every error is
logged with status fmi2Error instead, and the status shim of the build (``orchestration/fmubuild/fmi2_shim.c``) returns
fmi2Error for a call that logged one.
"""

from __future__ import annotations

import math
import traceback

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

N_SENSORS = 11
#: rows declared per slice output: the paper crop's 120 y nodes (Δx 0.02 over y ∈ [−1.2, 1.2), the
#: defaults below); the model description is fixed at build time, so rows beyond crop_ny are NaN and a
#: crop with more rows is refused when slices are enabled
N_SLICE_ROWS = 120
PAR, CALC, INP, OUT = (Fmi2Causality.parameter, Fmi2Causality.calculatedParameter, Fmi2Causality.input,
                       Fmi2Causality.output)
#: the FMU's states; calls outside the listed states return fmi2Error
INSTANTIATED, INITIALISING, STEPPING, TERMINATED, FAILED = ("instantiated", "initialisation mode",
                                                          "step mode", "terminated", "failed")


class LatentGustSolver(Fmi2Slave):
    author = "LatentGust"
    description = ("2D incompressible flow about a pitching NACA 0012 with a Gaussian gust (solver_fmu). "
                   "Time in c/U_inf, lengths in c, angles in rad.")
    #: unit of every variable (the build step writes them into modelDescription.xml)
    units: dict[str, str] = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._state = INSTANTIATED
        self._solver = None
        self._steps = 0
        self._p = dict(
            reynolds=100.0, dx=0.02, domain=[-2.0, 4.0, -2.0, 2.0], crop=[-1.5, 3.3, -1.2, 1.2],
            motion="ramp", alpha0=0.0, K=0.125, delta_alpha=math.pi / 6, t_ramp=1.0, alpha_rate_bound=2.5,
            gust=True, gust_Dx=2.0, gust_Dy=0.0, gust_sigma=0.1, gust_sigma_t=0.1, gust_x0=-0.8, gust_y0=0.0,
            gust_t0=1.0, start="steady", precursor_time=20.0, communication_step=0.024, substeps=0, cfl=1.0,
            crop_file="", crop_every=1, slices_enabled=False, wake="buffer")
        from solver_fmu.cases import SLICE_X

        self._slice_x = tuple(float(v) for v in SLICE_X)
        n_sl = len(self._slice_x)
        self._out = dict(alpha=0.0, alpha_dot=0.0, C_L=0.0, C_D=0.0, cp=np.zeros(N_SENSORS),
                         slices=np.full((n_sl, N_SLICE_ROWS), np.nan))
        self._slice_cols: list[int] = []
        self._alpha_in = 0.0
        self._calc = dict(dt_solver=0.0, crop_nx=0, crop_ny=0, sensor_fraction=np.zeros(N_SENSORS),
                          slice_node_x=np.full(n_sl, np.nan))

        def par(name, cls, desc, unit="1", index=None, key=None):
            key = key or name
            if index is None:
                get = lambda: self._p[key]  # noqa: E731
                put = lambda v: self._set_parameter(key, v)  # noqa: E731
            else:
                get = lambda: self._p[key][index]  # noqa: E731
                put = lambda v: self._set_parameter(key, v, index)  # noqa: E731
            self._reg(cls(name, causality=PAR, variability=Fmi2Variability.fixed, description=desc,
                          getter=get, setter=put), unit)

        par("reynolds", Real, "Reynolds number U_inf c / nu")
        par("dx", Real, "grid spacing", "c")
        for i, side in enumerate(("x_min", "x_max", "y_min", "y_max")):
            par(f"domain[{i + 1}]", Real, f"vorticity domain {side} (inertial frame)", "c", i, "domain")
        for i, side in enumerate(("x_min", "x_max", "y_min", "y_max")):
            par(f"crop[{i + 1}]", Real, f"recorded vorticity window {side} (inertial frame)", "c", i, "crop")
        par("wake", String, "vorticity leaving the domain: 'buffer' (kept as coarse vortex blobs, the default), "
            "'drop' (the paper's rule) or a JSON object of solver_fmu.config.WakeConfig fields")
        par("motion", String, "pitch motion: 'ramp' (Eldredge ramp, K), 'fixed' (alpha0) or 'external' "
            "(input alpha_in)")
        par("alpha0", Real, "initial angle of attack (nose up positive)", "rad")
        par("K", Real, "ramp pitch rate K = alpha_dot_0 c / (2 U_inf)")
        par("delta_alpha", Real, "ramp amplitude", "rad")
        par("t_ramp", Real, "ramp start time", "c/U_inf")
        par("alpha_rate_bound", Real, "bound on |d alpha/dt| of the external input (sets the time step)",
            "rad U_inf/c")
        par("gust", Boolean, "Gaussian body-force gust on")
        par("gust_Dx", Real, "gust impulse D_x")
        par("gust_Dy", Real, "gust impulse D_y")
        par("gust_sigma", Real, "gust width sigma_x = sigma_y", "c")
        par("gust_sigma_t", Real, "gust duration sigma_t", "c/U_inf")
        par("gust_x0", Real, "gust centre x0", "c")
        par("gust_y0", Real, "gust centre y0", "c")
        par("gust_t0", Real, "gust centre time t0", "c/U_inf")
        par("start", String, "'steady' (steady precursor flow at alpha0, cached) or 'rest'")
        par("precursor_time", Real, "duration of the steady precursor run", "c/U_inf")
        par("communication_step", Real, "the master's communication step h (every doStep must use it)",
            "c/U_inf")
        par("substeps", Integer, "solver steps per communication step "
            "(0: adaptive, Δt = h/k chosen per step by solver_fmu.timestep)")
        par("cfl", Real, "CFL number of the automatic substep choice")
        par("crop_file", String, "file the vorticity crop is written to (.npy float32 (ny, nx), atomic "
            "replace); empty: not written")
        par("crop_every", Integer, "write the crop every N communication steps (and after initialisation)")
        par("slices_enabled", Boolean, f"output the vorticity on the vertical slices slice_x[1..{n_sl}] "
            "(omega_slice[j,i]); false: those outputs are NaN")
        self._reg(Real("alpha_in", causality=INP, start=0.0, getter=lambda: self._alpha_in,
                       setter=self._set_alpha_in,
                       description="angle of attack commanded for the END of the next step (motion='external'); "
                                   "alpha moves linearly from its current value over the step"), "rad")

        def out(name, unit, desc, get, start=0.0):
            self._reg(Real(name, causality=OUT, variability=Fmi2Variability.continuous, initial=Fmi2Initial.exact,
                           start=start, description=desc, getter=get), unit)

        for i in range(N_SENSORS):
            side = ("suction side, from near the TE" if i < 5 else "leading edge" if i == 5
                    else "pressure side, back to the TE")
            out(f"Cp[{i + 1}]", "1", f"pressure coefficient at sensor {i + 1} ({side})",
                lambda i=i: self._out["cp"][i])
        out("C_L", "1", "lift coefficient", lambda: self._out["C_L"])
        out("C_D", "1", "drag coefficient", lambda: self._out["C_D"])
        out("alpha", "rad", "angle of attack", lambda: self._out["alpha"])
        out("alpha_dot", "rad U_inf/c", "pitch rate d alpha/dt", lambda: self._out["alpha_dot"])
        for j, xv in enumerate(self._slice_x):
            for i in range(N_SLICE_ROWS):
                out(f"omega_slice[{j + 1},{i + 1}]", "U_inf/c",
                    f"vorticity on slice {j + 1} (x = {xv:g} c: the crop column slice_node_x[{j + 1}]) at crop row "
                    f"{i + 1} (y = crop y_min + {i} dx); NaN if slices_enabled is false or {i + 1} > crop_ny",
                    lambda j=j, i=i: self._out["slices"][j, i], start=math.nan)

        def calc(name, cls, unit, desc, get):
            self._reg(cls(name, causality=CALC, variability=Fmi2Variability.fixed, initial=Fmi2Initial.calculated,
                          description=desc, getter=get), unit)

        calc("dt_solver", Real, "c/U_inf",
             "the first solver step (communication_step / k; adaptive unless substeps is set)",
             lambda: self._calc["dt_solver"])
        calc("crop_nx", Integer, "1", "crop columns (x)", lambda: self._calc["crop_nx"])
        calc("crop_ny", Integer, "1", "crop rows (y)", lambda: self._calc["crop_ny"])
        for i in range(N_SENSORS):
            calc(f"sensor_fraction[{i + 1}]", Real, "1",
                 f"arc-length fraction of sensor {i + 1} from the TE over the upper side",
                 lambda i=i: self._calc["sensor_fraction"][i])
        for j, xv in enumerate(self._slice_x):
            self._reg(Real(f"slice_x[{j + 1}]", causality=Fmi2Causality.local, variability=Fmi2Variability.constant,
                           initial=Fmi2Initial.exact, start=xv, getter=lambda xv=xv: xv,
                           description=f"x of vertical vorticity slice {j + 1} (solver_fmu.cases.SLICE_X; a constant "
                                       "of the model description, readable before instantiation)"), "c")
            calc(f"slice_node_x[{j + 1}]", Real, "c", f"x of the crop column slice {j + 1} reads (the crop node "
                 "nearest to slice_x, as estimator_fmu.observations.slice_mask picks it); NaN if slices are disabled",
                 lambda j=j: self._calc["slice_node_x"][j])

    # -- variables ------------------------------------------------------------------------
    def _reg(self, var, unit: str) -> None:
        self.register_variable(var, nested=False)
        type(self).units[var.name] = unit

    def _set_parameter(self, key, value, index=None) -> None:
        if self._state not in (INSTANTIATED, INITIALISING):
            self._error(f"parameter {key!r} is fixed: it can be set only before "
                        f"fmi2ExitInitializationMode (state: {self._state}); value {value!r} ignored")
            return
        if index is None:
            self._p[key] = value
        else:
            self._p[key][index] = value

    def _set_alpha_in(self, value) -> None:
        self._alpha_in = float(value)

    def _error(self, msg: str) -> bool:
        self.log(msg, Fmi2Status.error)
        return False

    # -- FMI calls ------------------------------------------------------------------------
    def enter_initialization_mode(self):
        if self._state != INSTANTIATED:
            self._error(f"fmi2EnterInitializationMode in state {self._state!r}: expected 'instantiated'")
            return
        self._state = INITIALISING

    def config(self):
        """The :class:`SolverConfig` the parameters describe (raises ConfigError)."""
        from solver_fmu.config import GustConfig, MotionConfig, MotionKind, SolverConfig, parse_wake
        from solver_fmu.errors import ConfigError

        p = self._p
        try:
            kind = MotionKind(p["motion"])
        except ValueError:
            raise ConfigError("motion", p["motion"], "'ramp', 'fixed' or 'external'") from None
        if kind is MotionKind.TABLE:
            raise ConfigError("motion", p["motion"], "'ramp', 'fixed' or 'external' (a table is not an FMU input)")
        motion = MotionConfig(kind=kind, alpha0=p["alpha0"], K=p["K"], delta_alpha=p["delta_alpha"],
                              t_ramp=p["t_ramp"], alpha_rate_bound=p["alpha_rate_bound"])
        gust = (GustConfig(Dx=p["gust_Dx"], Dy=p["gust_Dy"], sigma_x=p["gust_sigma"], sigma_y=p["gust_sigma"],
                           sigma_t=p["gust_sigma_t"], x0=p["gust_x0"], y0=p["gust_y0"], t0=p["gust_t0"])
                if p["gust"] else None)
        h = p["communication_step"]
        if not (isinstance(h, float) and math.isfinite(h) and 0 < h <= 1.0):
            raise ConfigError("communication_step", h, "0 < h ≤ 1 convective time")
        if not (isinstance(p["substeps"], int) and 0 <= p["substeps"] <= 100000):
            raise ConfigError("substeps", p["substeps"], "an integer in [0, 100000] (0: automatic)")
        if not (isinstance(p["crop_every"], int) and p["crop_every"] >= 1):
            raise ConfigError("crop_every", p["crop_every"], "an integer ≥ 1")
        if not isinstance(p["slices_enabled"], bool):
            raise ConfigError("slices_enabled", p["slices_enabled"], "a Boolean")
        cfg = SolverConfig(reynolds=p["reynolds"], dx=p["dx"], domain=tuple(p["domain"]), crop=tuple(p["crop"]),
                           wake=parse_wake(p["wake"]), motion=motion, gust=gust, t_final=1e6, cfl=p["cfl"],
                           start=p["start"], precursor_time=p["precursor_time"])
        if p["substeps"]:
            return cfg.replace(dt=h / p["substeps"], store_interval=h)
        return cfg.replace(store_interval=h)  # the adaptive ladder Δt = h/k (solver_fmu.timestep)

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
        from solver_fmu.run import start_state
        from solver_fmu.solver import Solver

        solver = start_state(Solver(self.config()))
        self._solver = solver
        self._calc.update(dt_solver=solver.dt, crop_nx=len(solver.crop_x), crop_ny=len(solver.crop_y),
                          sensor_fraction=np.asarray(solver.sensor_fractions, float))
        self._alpha_in = solver.motion.alpha(0.0)
        if self._p["slices_enabled"]:
            self._slice_cols = self._slice_columns(solver)
            self._calc["slice_node_x"] = np.asarray(solver.crop_x, float)[self._slice_cols]
        self._publish()
        self._write_crop()

    def _slice_columns(self, solver) -> list[int]:
        """The crop column of each slice: the node nearest to its x (``np.argmin``: the first of a
        tie, the rule of ``estimator_fmu.observations.slice_mask`` on the card's crop x, which are
        these nodes); the master compares both sides' ``slice_node_x`` before stepping."""
        from solver_fmu.errors import ConfigError

        x, ny = np.asarray(solver.crop_x, float), len(solver.crop_y)
        if ny > N_SLICE_ROWS:
            raise ConfigError("crop rows (slices_enabled)", ny, f"≤ {N_SLICE_ROWS} (the slice outputs declared)")
        cols = []
        for xv in self._slice_x:
            if not x[0] <= xv <= x[-1]:
                raise ConfigError("slice_x (slices_enabled)", xv, f"inside the crop nodes [{x[0]:g}, {x[-1]:g}]")
            cols.append(int(np.argmin(np.abs(x - xv))))
        return cols

    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._state != STEPPING:
            return self._error(f"fmi2DoStep in state {self._state!r}: expected step mode "
                               "(after fmi2ExitInitializationMode, before fmi2Terminate)")
        s, h = self._solver, self._p["communication_step"]
        if abs(step_size - h) > 1e-9 * h:
            return self._error(f"communication step {step_size!r} differs from the parameter "
                               f"communication_step = {h!r} (the solver step dt = {s.dt!r} divides it)")
        if abs(current_time - s.t) > 1e-9:
            return self._error(f"fmi2DoStep at t = {current_time!r}, but the solver is at t = {s.t!r}")
        try:
            t_next = (round(s.t / h) + 1) * h  # on the storage grid: advance lands on it exactly
            if s.is_external:
                s.set_alpha_target(t_next, self._alpha_in)
            s.advance(t_next)
            self._steps += 1
            self._publish()
            if self._steps % self._p["crop_every"] == 0:
                self._write_crop()
        except Exception as err:  # noqa: BLE001 — every failure becomes fmi2Error, never a host crash
            self._state = FAILED
            detail = "" if _named(err) else "\n" + traceback.format_exc()
            return self._error(f"{type(err).__name__}: {err}{detail}")
        return True

    def terminate(self):
        self._state = TERMINATED

    # -- outputs --------------------------------------------------------------------------
    def _publish(self) -> None:
        d = self._solver.diagnostics()
        self._out.update(alpha=d.alpha, alpha_dot=d.alpha_dot, C_L=d.cl, C_D=d.cd, cp=np.asarray(d.cp, float))
        self._crop = d.vorticity
        if self._slice_cols:
            ny = d.vorticity.shape[0]
            self._out["slices"][:, :ny] = np.asarray(d.vorticity, float)[:, self._slice_cols].T

    def _write_crop(self) -> None:
        path = self._p["crop_file"]
        if not path:
            return
        from solver_fmu.files import atomic_path

        with atomic_path(path) as tmp:
            np.save(tmp, np.asarray(self._crop, np.float32))


def _named(err: Exception) -> bool:
    """A package error (its message is the diagnosis) rather than a bug (show the traceback)."""
    return type(err).__module__.startswith("solver_fmu")
