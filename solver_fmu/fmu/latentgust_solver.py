"""FMI 2 co-simulation slave of the flow solver (pythonfmu).

Maps FMI variables onto :class:`solver_fmu.Solver`: parameters → :class:`SolverConfig` (validated
at fmi2ExitInitializationMode; a :class:`ConfigError` becomes fmi2Error with its message),
``fmi2DoStep(t, h)`` → ``set_alpha_target`` (external motion) + ``advance(t + h)``, then the
diagnostics → outputs. The solver steps on the ladder Δt = communication_step / k (k chosen per
communication step by the solver's adaptive rule, or fixed by ``substeps``), so that every
communication point is a solver step. The vorticity crop goes out through the file named by
the ``crop_file`` parameter (a ``.npy`` float32 array (ny, nx), written atomically; checked before
the start state: ``latentgust_contract.files``), so a master
gets the field through FMI without importing this package. With ``slices_enabled`` the FMU also
outputs the vorticity on the paper's vertical slices (``solver_fmu.cases.SLICE_X``) as the scalars
``omega_slice[j,i]`` (slice j, crop row i); disabled, those outputs exist and are NaN.

The variables are the rows of ``latentgust_contract.signals.SOLVER``; the FMI state machine, its
guard and the error handling are the contract's (:class:`latentgust_contract.fmu.ContractSlave`).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from latentgust_contract.errors import ContractError
from latentgust_contract.files import check_output_file, write_atomic
from latentgust_contract.fmu import ContractSlave, Refused
from latentgust_contract.geometry import nearest_column
from latentgust_contract.signals import N_SENSORS, N_SLICE_ROWS, N_SLICES, SOLVER


class LatentGustSolver(ContractSlave):
    author = "LatentGust"
    description = ("2D incompressible flow about a pitching NACA 0012 with a Gaussian gust (solver_fmu). "
                   "Time in c/U_inf, lengths in c, angles in rad.")
    signals = SOLVER
    package = "solver_fmu"

    def setup(self) -> None:
        from solver_fmu.cases import SLICE_X

        if len(SLICE_X) != N_SLICES:
            raise ValueError(f"solver_fmu.cases.SLICE_X has {len(SLICE_X)} slices, the signal table {N_SLICES}")
        self._solver = None
        self._steps = 0
        self._slice_cols: list[int] = []
        self.values = dict(alpha_in=0.0, alpha=0.0, alpha_dot=0.0, C_L=0.0, C_D=0.0, Cp=np.zeros(N_SENSORS),
                           omega_slice=np.full((N_SLICES, N_SLICE_ROWS), np.nan), dt_solver=0.0,
                           wake_config="", crop_nx=0,
                           crop_ny=0, sensor_fraction=np.zeros(N_SENSORS), slice_x=tuple(float(v) for v in SLICE_X),
                           slice_node_x=np.full(N_SLICES, np.nan))

    def config(self):
        """The :class:`SolverConfig` the parameters describe (raises ConfigError)."""
        from solver_fmu.config import GustConfig, MotionConfig, MotionKind, SolverConfig, parse_wake
        from solver_fmu.errors import ConfigError

        p = self.p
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
        rows = {s.name: s for s in SOLVER}
        for name in ("communication_step", "substeps", "crop_every", "slices_enabled"):
            try:
                rows[name].check(p[name])
            except ContractError as err:
                raise ConfigError(name, p[name], err.expected) from None
        h = p["communication_step"]
        cfg = SolverConfig(reynolds=p["reynolds"], dx=p["dx"], domain=tuple(p["domain"]), crop=tuple(p["crop"]),
                           wake=parse_wake(p["wake"]), motion=motion, gust=gust, t_final=1e6, cfl=p["cfl"],
                           start=p["start"], precursor_time=p["precursor_time"])
        if p["substeps"]:
            return cfg.replace(dt=h / p["substeps"], store_interval=h)
        return cfg.replace(store_interval=h)  # the adaptive ladder Δt = h/k (solver_fmu.timestep)

    def initialise(self) -> None:
        from solver_fmu.run import start_state
        from solver_fmu.solver import Solver

        config = self.config()
        check_output_file("crop_file", self.p["crop_file"])  # before the start state (a precursor: minutes)
        solver = start_state(Solver(config))
        self._solver = solver
        wake = solver.config.wake
        self.values.update(dt_solver=solver.dt, crop_nx=len(solver.crop_x), crop_ny=len(solver.crop_y),
                           wake_config=json.dumps(None if wake is None else dataclasses.asdict(wake), sort_keys=True),
                           sensor_fraction=np.asarray(solver.sensor_fractions, float))
        self.values["alpha_in"] = solver.motion.alpha(0.0)
        if self.p["slices_enabled"]:
            self._slice_cols = self._slice_columns(solver)
            self.values["slice_node_x"] = np.asarray(solver.crop_x, float)[self._slice_cols]
        self._publish()
        self._write_crop()

    def _slice_columns(self, solver) -> list[int]:
        """The crop column of each slice (``latentgust_contract.geometry.nearest_column``, the rule
        the estimator applies to the card's crop x, which are these nodes); the master compares both
        sides' ``slice_node_x`` before stepping."""
        from solver_fmu.errors import ConfigError

        x, ny = np.asarray(solver.crop_x, float), len(solver.crop_y)
        if ny > N_SLICE_ROWS:
            raise ConfigError("crop rows (slices_enabled)", ny, f"≤ {N_SLICE_ROWS} (the slice outputs declared)")
        cols = []
        for xv in self.values["slice_x"]:
            c = nearest_column(x, xv)
            if c is None:
                raise ConfigError("slice_x (slices_enabled)", xv, f"inside the crop nodes [{x[0]:g}, {x[-1]:g}]")
            cols.append(c)
        return cols

    def step(self, current_time: float, step_size: float) -> None:
        s, h = self._solver, self.p["communication_step"]
        m = round(step_size / h)  # a doStep of m·communication_step: m steps of the storage grid
        if m < 1 or abs(step_size - m * h) > 1e-9 * step_size:
            raise Refused(f"communication step {step_size!r} differs from the parameter "
                          f"communication_step = {h!r} times a whole number (the solver step dt = {s.dt!r} "
                          "divides it)")
        if abs(current_time - s.t) > 1e-9:
            raise Refused(f"fmi2DoStep at t = {current_time!r}, but the solver is at t = {s.t!r}")
        t_next = (round(s.t / h) + m) * h  # on the storage grid: advance lands on it exactly
        if s.is_external:
            s.set_alpha_target(t_next, self.values["alpha_in"])
        s.advance(t_next)
        self._steps += 1
        self._publish()
        if self._steps % self.p["crop_every"] == 0:
            self._write_crop()

    # -- outputs --------------------------------------------------------------------------
    def _publish(self) -> None:
        d = self._solver.diagnostics()
        self.values.update(alpha=d.alpha, alpha_dot=d.alpha_dot, C_L=d.cl, C_D=d.cd, Cp=np.asarray(d.cp, float))
        self._crop = d.vorticity
        if self._slice_cols:
            ny = d.vorticity.shape[0]
            self.values["omega_slice"][:, :ny] = np.asarray(d.vorticity, float)[:, self._slice_cols].T

    def _write_crop(self) -> None:
        if self.p["crop_file"]:
            crop = np.asarray(self._crop, np.float32)
            write_atomic("crop_file", self.p["crop_file"], lambda f: np.save(f, crop))
