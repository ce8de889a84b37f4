"""FMI 2 co-simulation slave of the latent EnKF (pythonfmu).

Maps FMI variables onto :class:`estimator_fmu.fmu.session.OnlineEstimator`: parameters →
:class:`EstimatorSettings` and the model artifact (``model_path``; empty: the artifact bundled
as ``resources/model``), loaded at fmi2ExitInitializationMode; one ``fmi2DoStep`` = one
forecast–analysis cycle with the inputs ``Cp[1]``…``Cp[11]`` (physical Cp; NaN: that sensor is
missing in this cycle) and, when the ``slices`` parameter names vertical vorticity slices, the
inputs ``omega_slice[j,i]`` (physical vorticity of slice j at crop row i; NaN: missing). The
step must equal the model's forecast Δt (``model_dt``).

The variables are the rows of ``latentgust_contract.signals.ESTIMATOR``; the FMI state machine,
its guard and the error handling are the contract's (:class:`latentgust_contract.fmu.ContractSlave`):
a named error (missing model, bad parameter, divergence) is logged with status fmi2Error and the
call returns fmi2Error.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pythonfmu.enums import Fmi2Status

from latentgust_contract.card import CardSummary
from latentgust_contract.files import check_output_file, write_atomic
from latentgust_contract.fmu import ContractSlave, Refused
from latentgust_contract.signals import ESTIMATOR, ESTIMATOR_BY_NAME, N_LATENT_MAX, N_SENSORS, N_SLICE_ROWS, N_SLICES

QUANTITIES = ("C_L", "C_D", "alpha", "alpha_dot")


class LatentGustEstimator(ContractSlave):
    author = "LatentGust"
    description = ("Latent-space stochastic EnKF (estimator_fmu): surface pressure in, loads, kinematics and "
                   "latent state out (mean and standard deviation). Time in c/U_inf, angles in rad.")
    signals = ESTIMATOR
    package = "estimator_fmu"

    def setup(self) -> None:
        self._est, self._t0, self._t = None, 0.0, 0.0
        v = {f"{q}_{s}": 0.0 for q in QUANTITIES for s in ("mean", "std")}
        v.update(Cp=np.full(N_SENSORS, np.nan), omega_slice=np.full((N_SLICES, N_SLICE_ROWS), np.nan),
                 Cp_mean=np.zeros(N_SENSORS), Cp_std=np.zeros(N_SENSORS), xi_mean=np.zeros(N_LATENT_MAX),
                 xi_std=np.zeros(N_LATENT_MAX), innovation_rms=0.0, spread=0.0, n_assimilated=0, cycle=0,
                 n_rejected=0, rejected_total=0, ensemble_status=0, prior_inflation=1.0, recoveries=0,
                 latent_dim=0, model_dt=0.0, card_digest="", card_summary="", n_slices=0,
                 slice_x=np.full(N_SLICES, np.nan), slice_node_x=np.full(N_SLICES, np.nan))
        self.values = v

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._t0 = float(start_time or 0.0)  # the clock doStep's communication point is checked against

    def model_folder(self) -> Path:
        p = self.p["model_path"]
        if p:
            return Path(p)
        res = Path(self.resources or ".")
        return res / "model"

    def settings(self):
        """The :class:`EstimatorSettings` the parameters describe (raises a named error)."""
        from estimator_fmu.errors import ConfigError
        from latentgust_contract.settings import ROWS, EstimatorSettings

        p = self.p
        init = None
        if p["initial_latent"]:
            try:
                init = tuple(float(v) for v in json.loads(p["initial_latent"]))
            except (ValueError, TypeError) as err:
                raise ConfigError("initial_latent", p["initial_latent"], "a JSON list of numbers") from err
        kw = {name: bool(p[row.name]) if row.type == "Boolean" else p[row.name] for name, row in ROWS.items()}
        v = ESTIMATOR_BY_NAME["process_noise_variance"].check(p["process_noise_variance"])  # 0: the card's Q
        return EstimatorSettings(**kw, initial_latent=init, slices=_parse_slices(p["slices"]), piv=bool(p["piv_file"]),
                                 process_noise_variance=float(v) if v else None)

    def initialise(self) -> None:
        from estimator_fmu.artifact import load_model
        from estimator_fmu.errors import ConfigError
        from estimator_fmu.fmu.session import OnlineEstimator, card_digest

        p = self.p
        folder = self.model_folder()
        if not p["model_path"] and not (folder / "card.json").exists():
            raise ConfigError("model_path", "", "a model folder: this FMU was built without a bundled model "
                              "(resources/model), so set model_path")
        ESTIMATOR_BY_NAME["vorticity_every"].check(p["vorticity_every"])
        for key in ("vorticity_file", "vorticity_std_file"):  # before the model loads
            check_output_file(key, p[key])
        settings = self.settings()
        model = load_model(folder)
        if model.n > N_LATENT_MAX:
            raise ConfigError("model latent_dim", model.n, f"≤ {N_LATENT_MAX} (the FMU's latent outputs)")
        if settings.slices and model.crop_y.size > N_SLICE_ROWS:
            raise ConfigError("model crop rows (slices)", model.crop_y.size, f"≤ {N_SLICE_ROWS} (the slice inputs)")
        self._est = OnlineEstimator(model, settings)
        k = len(settings.slices)
        sx, nx = np.full(N_SLICES, np.nan), np.full(N_SLICES, np.nan)
        sx[:k], nx[:k] = settings.slices, self._est.slice_node_x
        self.values.update(latent_dim=model.n, model_dt=float(model.forecast.dt), card_digest=card_digest(folder),
                           card_summary=CardSummary.from_card(model.card).to_json(), n_slices=k, slice_x=sx,
                           slice_node_x=nx)
        self._t = self._t0
        self._publish()
        self._write_vorticity()  # the prior's field at t0, as the solver writes its initial crop

    def step(self, current_time: float, step_size: float) -> None:
        dt = self.values["model_dt"]
        m = round(step_size / dt)  # a doStep of m·model_dt is m cycles, the inputs assimilated in the last
        if m < 1 or abs(step_size - m * dt) > 1e-9 * step_size:
            hint = (" (the DefaultExperiment's stepSize is the Δt of the model bundled at build time, or of the "
                    "shipped models without one, not of the model_path model)" if self.p["model_path"] else "")
            raise Refused(f"communication step {step_size!r} differs from the model's forecast step "
                          f"model_dt = {dt!r} times a whole number (one filter cycle per model_dt): set the host's "
                          f"communication step to model_dt = {dt!r} or a whole multiple of it{hint}")
        if abs(current_time - self._t) > 1e-9 * max(1.0, abs(self._t)):
            raise Refused(f"fmi2DoStep at t = {current_time!r}, but the estimator is at t = {self._t!r}")
        cp = self.values["Cp"]
        if np.isinf(cp).any():
            j = int(np.flatnonzero(np.isinf(cp))[0])
            raise Refused(f"input Cp[{j + 1}] = {cp[j]}: expected a finite value or NaN (missing)")
        k, ny = self.values["n_slices"], self._est.model.crop_y.size
        sl = self.values["omega_slice"][:k, :ny].copy() if k else None
        if k and np.isinf(sl).any():
            j, i = (int(v) for v in np.argwhere(np.isinf(sl))[0])
            raise Refused(f"input omega_slice[{j + 1},{i + 1}] = {sl[j, i]}: expected a finite value or NaN "
                          "(missing)")
        piv = None
        if self.p["piv_file"]:
            try:
                piv = np.load(self.p["piv_file"], allow_pickle=False)
            except (OSError, ValueError) as err:
                raise Refused(f"piv_file {self.p['piv_file']!r}: cannot read a .npy field ({err}); the master "
                              "writes it before every doStep") from None
        for _ in range(m - 1):  # forecast-only cycles: nothing measured before the step's end
            self._est.step(np.full(N_SENSORS, np.nan), None if sl is None else np.full_like(sl, np.nan), None)
        self._est.step(cp.copy(), sl, piv)
        for msg in self._est.messages:  # dropped readings, a collapsed ensemble: fmi2Warning (the status shim)
            self.log(msg, Fmi2Status.warning)
        self._t = current_time + step_size
        self._publish()
        if self._est.k % self.p["vorticity_every"] == 0:
            self._write_vorticity()

    # -- outputs --------------------------------------------------------------------------
    def _publish(self) -> None:
        s = self._est.summary()
        n = self._est.model.n
        v = self.values
        for q in QUANTITIES:
            v[f"{q}_mean"], v[f"{q}_std"] = s[q]
        v["Cp_mean"], v["Cp_std"] = s["Cp"]
        v["xi_mean"][:n], v["xi_std"][:n] = s["xi"]
        e = self._est
        v.update(spread=s["spread"], innovation_rms=e.innovation_rms, n_assimilated=e.n_assimilated, cycle=e.k,
                 n_rejected=e.n_rejected + e.n_stuck, rejected_total=e.rejected_total, ensemble_status=e.status,
                 prior_inflation=e.prior_inflation, recoveries=e.recoveries)

    def _write_vorticity(self) -> None:
        for key, field in (("vorticity_file", self._est.vorticity_mean),
                           ("vorticity_std_file", self._est.vorticity_std)):
            if self.p[key]:
                values = field()
                write_atomic(key, self.p[key], lambda f, values=values: np.save(f, values))


def _parse_slices(text: str) -> tuple[float, ...]:
    """The ``slices`` parameter: 'none'/'' → (); a JSON list of ≤ N_SLICES numbers → their x."""
    from estimator_fmu.errors import ConfigError

    if text.strip().lower() in ("", "none"):
        return ()
    want = f"'none' or a JSON list of at most {N_SLICES} x positions (c), e.g. '[-0.3, 0.5, 1.1]'"
    try:
        xs = json.loads(text)
    except ValueError:
        raise ConfigError("slices", text, want) from None
    if not (isinstance(xs, list) and len(xs) <= N_SLICES
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in xs)):
        raise ConfigError("slices", text, want)
    return tuple(float(v) for v in xs)
