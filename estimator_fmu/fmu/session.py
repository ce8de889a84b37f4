"""One online estimation run: a model artifact wired into the library's EnKF (no FMI here).

Units: ``step`` takes physical Cp (and, with ``slices``, the physical vorticity on them); the
card's normalisation maps them to network units, where the observation-noise variances apply (the
card's ``noise_units``); outputs are physical. The observation operator is the library's:
``fastpath.pressure_observation`` alone, or ``observations.concat`` of it with
``observations.column_vorticity`` on the crop columns ``observations.slice_mask`` picks (equal to
``masked_vorticity`` on that mask; only the columns' receptive field is decoded).
The filter is exactly ``EnKF.forecast`` then ``EnKF.analysis`` (what ``EnKF.cycle`` does), on
a ``numpy.random.default_rng(seed)`` that first draws the initial ensemble.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from latentgust_contract.settings import EstimatorSettings

from ..errors import ConfigError, NonFiniteEnsembleError, ShapeError
from ..fastpath import DenseStack, latent_dynamics, pressure_observation
from ..filters import EnKF, Inflation, Variant, gate
from ..models import HMM, InitialEnsemble, Observation
from ..networks import LOADS_OUTPUTS
from ..observations import column_vorticity, concat, masked_vorticity, slice_mask
from ..recovery import Recovery, catalogue_cp

VARIANTS = {"auto": Variant.AUTO, "senkf": Variant.SENKF, "es": Variant.ES_ENKF}
ADAPTIVE = {"none": Inflation.FIXED, "enkf_n": Inflation.ENKF_N, "innovation": Inflation.INNOVATION}
#: health status codes (the FMU's ``ensemble_status``)
OK, COLLAPSED = 0, 1
#: physical output name → (loads-head slice name, normalisation name)
LOADS = {"C_L": ("CL", "cl"), "C_D": ("CD", "cd"), "alpha": ("alpha", "alpha"), "alpha_dot": ("alphadot", "alpha_dot")}


def cp_variances(model, settings: EstimatorSettings) -> np.ndarray:
    """Σ_y of the pressure sensors (normalised units): the sensor noise, plus the pressure
    head's representation error from the card when ``settings.model_error``."""
    d = len(model.sensor_fractions)
    R = np.full(d, float(settings.noise_variance_cp))
    if settings.model_error:
        err = model.cp_model_error
        if err is None:
            raise ConfigError("model_error", True, "a model card with an observation_error block (cards "
                              "trained before 2026-12-15 lack it: retrain, or set model_error false)")
        R = R + err
    return R


def vorticity_variances(model, settings: EstimatorSettings, columns) -> np.ndarray:
    """Σ_y of the slice nodes (normalised units), in the operator's order (row by row, columns
    ascending): the sensor noise, plus the decoder's per-column representation error from the
    card when ``settings.model_error`` and the card has it (older cards: the noise alone)."""
    cols = sorted({int(c) for c in columns})
    ny = len(model.crop_y)
    R = np.full((ny, len(cols)), float(settings.noise_variance_vorticity))
    err = model.vorticity_model_error if settings.model_error else None
    if err is not None:
        R = R + err[cols][None, :]
    return R.ravel()


def card_digest(folder: str | Path) -> str:
    """sha256 (first 16 hex digits) of the card file's bytes."""
    return hashlib.sha256((Path(folder) / "card.json").read_bytes()).hexdigest()[:16]


class OnlineEstimator:
    """The filter state of one run: ensemble E (M, n), cycle counter, generator."""

    def __init__(self, model, settings: EstimatorSettings):
        self.model, self.settings = model, settings
        M = settings.ensemble_size
        n = model.n
        mu = model.xi_eq if settings.initial_latent is None else np.asarray(settings.initial_latent, float)
        if mu.shape != (n,) or not np.all(np.isfinite(mu)):
            raise ConfigError("initial_latent", list(np.atleast_1d(mu)), f"{n} finite numbers (latent_dim)")
        Q = model.Q if settings.process_noise_variance is None else settings.process_noise_variance * np.eye(n)
        dyn = latent_dynamics(model, Q=Q, dtype=np.float64, M_max=M)
        obs = pressure_observation(model, variance=cp_variances(model, settings), dtype=np.float64, M_max=M)
        self.slice_columns: tuple[int, ...] = ()
        self._vidx = None
        if settings.slices:
            obs, self.slice_columns, self._vidx = self._with_slices(obs, model, settings)
        if settings.piv:  # the whole crop; a reading's NaN nodes drop out per cycle
            ny, nx = model.field_shape
            obs = concat(obs, masked_vorticity(model.vorticity, np.ones((ny, nx), bool),
                                               vorticity_variances(model, settings, range(nx)),
                                               name="piv",  # batches of 16: faster than one of M
                                               field_shape=model.field_shape))
        obs = Observation(_SameEnsemble(obs.h), obs.d, obs.R, obs.blocks)
        self.hmm = HMM(dyn, obs, InitialEnsemble(mu + settings.initial_bias, settings.initial_variance),
                       dt=model.forecast.dt)
        self.enkf = EnKF(variant=VARIANTS[settings.variant], dtype=np.float64, **settings.filter_options(),
                         adaptive=ADAPTIVE[settings.adaptive_inflation], rho2_variance=settings.inflation_variance)
        self.rng = np.random.default_rng(settings.seed)
        self.E = self.hmm.initial.sample(self.rng, M, np.float64)
        self.k = 0
        self._loads = DenseStack(model.loads, np.float64, M)
        self.innovation_rms = 0.0
        self.n_assimilated = 0
        # health (issue 25): readings dropped this cycle and in all, ensemble status, messages
        self.n_rejected = self.rejected_total = self.n_stuck = 0
        self.status, self.collapsed_cycles, self.prior_inflation = OK, 0, 1.0
        self.messages: list[str] = []
        self._last_y, self._same = None, None
        self._spread_floor = settings.collapse_fraction * float(np.sqrt(np.mean(np.diag(np.atleast_2d(Q)))))
        err = model.loads_model_error if settings.predictive_error else None
        self._rep_var = {q: (err[q] if err else 0.0) for q in LOADS}
        self.recovery = None
        if settings.recovery_ratio > 0 and model.catalogue is not None:
            self.recovery = Recovery(model.catalogue, catalogue_cp(model), settings.recovery_ratio)
        cp_err = model.cp_model_error if settings.predictive_error else None
        self._cp_rep_var = (np.zeros(len(model.sensor_fractions)) if cp_err is None
                            else cp_err * np.asarray(model.card["normalisation"]["cp"]["std"], float) ** 2)

    @staticmethod
    def _with_slices(obs, model, settings):
        """Pressure + masked vorticity on the slices; the crop column of each slice (the one
        ``slice_mask`` marks for its x alone) and the row-major node order of h's vorticity part."""
        x, y = model.crop_x, model.crop_y
        cols = tuple(int(np.flatnonzero(slice_mask(x, y, [xv]).any(axis=0))[0]) for xv in settings.slices)
        if len(set(cols)) != len(cols):
            raise ConfigError("slices", list(settings.slices), "x positions on distinct crop columns "
                              f"(columns {list(cols)} of the card's crop x)")
        mask = slice_mask(x, y, settings.slices)
        # whole columns: decoded on their receptive field only, equal to masked_vorticity on mask
        vort = column_vorticity(model.vorticity, cols, vorticity_variances(model, settings, cols),
                                field_shape=model.field_shape)
        return concat(obs, vort), cols, np.flatnonzero(mask.ravel())

    @property
    def slice_node_x(self) -> np.ndarray:
        """x of the crop column each slice reads (the card's crop nodes)."""
        return self.model.crop_x[list(self.slice_columns)]

    def observation_vector(self, cp: np.ndarray, slices: np.ndarray | None = None,
                           piv: np.ndarray | None = None) -> np.ndarray:
        """y in the model's units: normalised Cp, then (with slices) the normalised vorticity in the
        operator's order (row-major over the mask). ``slices`` (k, ny): physical vorticity of slice j
        at crop row i; NaN = missing. ``piv`` (ny, nx): the physical PIV field on the crop nodes, NaN
        where not measured. The one place physical readings become network units."""
        y = np.asarray(self.model.normalise("cp", np.asarray(cp, np.float64)), np.float64)
        if self.settings.piv:
            f = None if piv is None else np.asarray(piv, np.float64)
            if f is None or f.shape != tuple(self.model.field_shape):
                raise ShapeError("piv", None if f is None else f.shape, f"{tuple(self.model.field_shape)} = (ny, nx)")
            if np.isinf(f).any():
                raise ShapeError("piv", "±inf values", "finite values or NaN (not measured)")
            return np.concatenate([y, np.asarray(self.model.normalise("vorticity", f.ravel()), np.float64)])
        if piv is not None:
            raise ShapeError("piv", np.shape(piv), "nothing: this estimator assimilates no PIV field")
        k = len(self.slice_columns)
        if not k:
            if slices is not None and np.size(slices):
                raise ShapeError("slices", np.shape(slices), "nothing: this estimator assimilates no slices")
            return y
        ny = self.model.crop_y.size
        v = np.asarray(slices, np.float64) if slices is not None else None
        if v is None or v.shape != (k, ny):
            raise ShapeError("slices", () if v is None else v.shape, f"({k}, {ny}) = (slices, crop rows)")
        field = np.full(self.model.field_shape, np.nan)
        field[:, list(self.slice_columns)] = v.T
        yv = np.asarray(self.model.normalise("vorticity", field.ravel()[self._vidx]), np.float64)
        return np.concatenate([y, yv])

    def step(self, cp: np.ndarray, slices: np.ndarray | None = None, piv: np.ndarray | None = None) -> None:
        """One cycle: forecast k−1 → k, analysis with the physical Cp (NaN = missing sensor) and,
        if the estimator has slices, their physical vorticity (k, ny) (NaN = missing node), or with
        PIV the physical field (ny, nx) (NaN = not measured)."""
        y = self.observation_vector(np.asarray(cp, np.float64), slices, piv)
        k = self.k + 1
        self.messages = []
        y = self._drop_stuck(y, k)
        Ef = self.enkf.forecast(self.E, self.hmm.time(k - 1), self.hmm.dynamics, self.rng, k)
        R = self.hmm.observation.R.variances
        if np.any(~np.isnan(y)):
            Y = self.hmm.observation.h(Ef)
            with np.errstate(over="ignore", invalid="ignore"):  # |z| of each reading (diagnostics; NaN: missing)
                self.innovation_z = np.abs(y - Y.mean(axis=0)) / np.sqrt(Y.var(axis=0, ddof=1) + R)
            bad = gate(Y, y, R, self.settings.innovation_gate)
            self.n_rejected = int(bad.sum())
            if self.n_rejected:
                self.rejected_total += self.n_rejected
                j = np.flatnonzero(bad)
                self.messages.append(f"cycle {k}: {self.n_rejected} reading(s) rejected by the innovation gate "
                                     f"(components {j[:5].tolist()}{'…' if j.size > 5 else ''}, first value "
                                     f"{y[j[0]]:.6g} in network units)")
                y = np.where(bad, np.nan, y)
        else:
            self.n_rejected = 0
            self.innovation_z = np.full(y.shape, np.nan)
        ok = ~np.isnan(y)
        if ok.any():
            resid = (y[ok] - self.hmm.observation.h(Ef)[:, ok].mean(axis=0)) / np.sqrt(R[ok])
            with np.errstate(over="ignore"):  # a reading let through by a disabled gate may overflow
                self.innovation_rms = float(np.sqrt(np.mean(resid**2)))
        else:
            self.innovation_rms = float("nan")
        self.E, info = self.enkf.analysis(Ef, y, self.hmm.observation, self.rng, k)
        self.n_assimilated = info.d_used
        self.prior_inflation = info.inflation
        self.k = k
        if self.recovery is not None:
            self._recover(k, y, R)
        self._check_ensemble(k)

    @property
    def recoveries(self) -> int:
        """Times the ensemble was moved to the training catalogue (:mod:`estimator_fmu.recovery`)."""
        return 0 if self.recovery is None else self.recovery.total

    def _recover(self, k: int, y: np.ndarray, R: np.ndarray) -> None:
        """The recovery check of cycle k on the pressure part of the reading as assimilated (gated,
        stuck sensors dropped): the ensemble moves, its anomalies kept, when the check says so."""
        d = len(self.model.sensor_fractions)
        cp = self._loads_of(self.E)[:, LOADS_OUTPUTS["cp"]]
        target = self.recovery.check(k, y[:d], R[:d], cp)
        if target is not None:
            self.E = self.E + (target - self.E.mean(axis=0))
            J_e, J_b = self.recovery.last
            self.messages.append(f"cycle {k}: ensemble moved to the training catalogue (whitened Cp misfit "
                                 f"{J_e:.3g}, the catalogue's best {J_b:.3g}, {self.recovery.persist} checks in a row)")

    def _drop_stuck(self, y: np.ndarray, k: int) -> np.ndarray:
        """Readings bit-identical to the previous cycle's for ``stuck_cycles`` cycles in a row are
        treated as missing (a frozen sensor); the count is ``n_stuck``."""
        n = self.settings.stuck_cycles
        if self._same is None or self._same.shape != y.shape:
            self._same = np.zeros(y.shape, int)
        else:
            self._same = np.where((y == self._last_y) & ~np.isnan(y), self._same + 1, 0)
        self._last_y = y.copy()
        stuck = (self._same >= n - 1) & ~np.isnan(y) if n > 0 else np.zeros(y.shape, bool)
        self.n_stuck = int(stuck.sum())
        if self.n_stuck:
            self.messages.append(f"cycle {k}: {self.n_stuck} reading(s) unchanged for {n} cycles (stuck): "
                                 f"treated as missing (components {np.flatnonzero(stuck)[:5].tolist()})")
        return np.where(stuck, np.nan, y)

    def _check_ensemble(self, k: int) -> None:
        """Non-finite spread: NonFiniteEnsembleError (cannot go on). Collapsed (status COLLAPSED, a
        message, i.e. an fmi2Warning): the latent spread below ``collapse_fraction`` · √mean diag Q, or
        the whitened spread of the decoded Cp, √(mean_j var Ĉp_j / Σ_y,j), below ``collapse_fraction``
        (a saturated decoder: members that differ but decode to one reading)."""
        with np.errstate(over="ignore", invalid="ignore"):
            spread = float(np.sqrt(np.mean(self.E.var(axis=0, ddof=1))))
        if not np.isfinite(spread):
            raise NonFiniteEnsembleError(k, "analysis ensemble spread", f"{spread} (the ensemble diverged)")
        cp = self._loads_of(self.E)[:, LOADS_OUTPUTS["cp"]]
        R = self.hmm.observation.R.variances[:cp.shape[1]]
        obs_spread = float(np.sqrt(np.mean(cp.var(axis=0, ddof=1) / R)))
        if spread < self._spread_floor or not obs_spread >= self.settings.collapse_fraction:
            self.status = COLLAPSED
            self.collapsed_cycles += 1
            self.messages.append(f"cycle {k}: ensemble collapsed: latent spread {spread:.3g} (floor "
                                 f"{self._spread_floor:.3g}), whitened Cp spread {obs_spread:.3g} (floor "
                                 f"{self.settings.collapse_fraction:.3g})")
        else:
            self.status = OK

    def _loads_of(self, E: np.ndarray) -> np.ndarray:
        """The loads head on E (network units), cached on E's identity (step's check and summary)."""
        if getattr(self, "_L_of", None) is not E:
            self._L, self._L_of = np.array(self._loads(E), copy=True), E
        return self._L

    def summary(self) -> dict[str, np.ndarray | float]:
        """Physical means and standard deviations (ddof 1) of the loads, Cp and the latent state; with
        ``predictive_error`` the loads' and Cp's σ² add the card's representation error of the head
        (``loads_variance``; Cp: ``cp_variance`` · std²), the predictive spread of the truth."""
        L = self._loads_of(self.E)
        out: dict = {}
        for name, (sl, norm) in LOADS.items():  # predictive σ² = ensemble variance + representation error
            v = self.model.denormalise(norm, L[:, LOADS_OUTPUTS[sl]][:, 0])
            out[name] = (float(v.mean()), float(np.sqrt(v.var(ddof=1) + self._rep_var[name])))
        cp = self.model.denormalise("cp", L[:, LOADS_OUTPUTS["cp"]])
        out["Cp"] = (cp.mean(axis=0), np.sqrt(cp.var(axis=0, ddof=1) + self._cp_rep_var))
        out["xi"] = (self.E.mean(axis=0), self.E.std(axis=0, ddof=1))
        out["spread"] = float(np.sqrt(np.mean(self.E.var(axis=0, ddof=1))))
        return out

    def vorticity_mean(self) -> np.ndarray:
        """Decoded vorticity of the ensemble-mean latent state, physical units, (ny, nx) float32."""
        return decoded_vorticity(self.model, self.E.mean(axis=0))

    def vorticity_std(self, chunk: int = 50) -> np.ndarray:
        """Ensemble standard deviation (ddof 1) of the decoded vorticity of every member, physical
        units, (ny, nx) float32: the posterior uncertainty map (M decoder evaluations)."""
        import torch

        with torch.no_grad():
            w = torch.cat([self.model.decoder(torch.as_tensor(self.E[a:a + chunk], dtype=torch.float32))[:, 0]
                           for a in range(0, self.E.shape[0], chunk)]).double().numpy()
        return np.asarray(self.model.denormalise_spread("vorticity", w.std(axis=0, ddof=1)), np.float32)


def decoded_vorticity(model, xi: np.ndarray) -> np.ndarray:
    """The decoder at one latent state ``xi`` (n,), physical units, (ny, nx) float32: the estimator's
    field (at the ensemble mean), also what the master draws for a unit that writes no field."""
    import torch

    with torch.no_grad():
        w = model.decoder(torch.as_tensor(np.asarray(xi)[None], dtype=torch.float32))
    return np.asarray(model.denormalise("vorticity", w[0, 0].numpy()), np.float32)


class _SameEnsemble:
    """h with a one-entry cache on the argument's identity: the health output (innovation) and
    ``EnKF.analysis`` evaluate h on the same forecast ensemble object, so the decoder runs once.
    The cached ensemble is held, so its id cannot be reused; nothing mutates E or h(E) in between."""

    def __init__(self, h):
        self.h, self._E, self._Y = h, None, None

    def __call__(self, E):
        if E is not self._E:
            self._Y, self._E = np.array(self.h(E), copy=True), E
        return self._Y
