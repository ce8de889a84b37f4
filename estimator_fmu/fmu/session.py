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

from ..errors import ConfigError, ShapeError
from ..fastpath import DenseStack, latent_dynamics, pressure_observation
from ..filters import EnKF, Variant
from ..models import HMM, InitialEnsemble, Observation
from ..networks import LOADS_OUTPUTS
from ..observations import column_vorticity, concat, masked_vorticity, slice_mask

VARIANTS = {"auto": Variant.AUTO, "senkf": Variant.SENKF, "es": Variant.ES_ENKF}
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
        self.enkf = EnKF(variant=VARIANTS[settings.variant], dtype=np.float64, **settings.filter_options())
        self.rng = np.random.default_rng(settings.seed)
        self.E = self.hmm.initial.sample(self.rng, M, np.float64)
        self.k = 0
        self._loads = DenseStack(model.loads, np.float64, M)
        self.innovation_rms = 0.0
        self.n_assimilated = 0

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
        y = self.observation_vector(cp, slices, piv)
        k = self.k + 1
        Ef = self.enkf.forecast(self.E, self.hmm.time(k - 1), self.hmm.dynamics, self.rng, k)
        ok = ~np.isnan(y)
        if ok.any():
            R = self.hmm.observation.R.variances[ok]
            resid = (y[ok] - self.hmm.observation.h(Ef)[:, ok].mean(axis=0)) / np.sqrt(R)
            self.innovation_rms = float(np.sqrt(np.mean(resid**2)))
        else:
            self.innovation_rms = float("nan")
        self.E, info = self.enkf.analysis(Ef, y, self.hmm.observation, self.rng, k)
        self.n_assimilated = info.d_used
        self.k = k

    def summary(self) -> dict[str, np.ndarray | float]:
        """Physical means and standard deviations (ddof 1) of the loads, Cp and the latent state."""
        L = self._loads(self.E)
        out: dict = {}
        for name, (sl, norm) in LOADS.items():
            v = self.model.denormalise(norm, L[:, LOADS_OUTPUTS[sl]][:, 0])
            out[name] = (float(v.mean()), float(v.std(ddof=1)))
        cp = self.model.denormalise("cp", L[:, LOADS_OUTPUTS["cp"]])
        out["Cp"] = (cp.mean(axis=0), cp.std(axis=0, ddof=1))
        out["xi"] = (self.E.mean(axis=0), self.E.std(axis=0, ddof=1))
        out["spread"] = float(np.sqrt(np.mean(self.E.var(axis=0, ddof=1))))
        return out

    def vorticity_mean(self) -> np.ndarray:
        """Decoded vorticity of the ensemble-mean latent state, physical units, (ny, nx) float32."""
        import torch

        with torch.no_grad():
            w = self.model.decoder(torch.as_tensor(self.E.mean(axis=0)[None], dtype=torch.float32))
        return np.asarray(self.model.denormalise("vorticity", w[0, 0].numpy()), np.float32)

    def vorticity_std(self, chunk: int = 50) -> np.ndarray:
        """Ensemble standard deviation (ddof 1) of the decoded vorticity of every member, physical
        units, (ny, nx) float32: the posterior uncertainty map (M decoder evaluations)."""
        import torch

        with torch.no_grad():
            w = torch.cat([self.model.decoder(torch.as_tensor(self.E[a:a + chunk], dtype=torch.float32))[:, 0]
                           for a in range(0, self.E.shape[0], chunk)]).double().numpy()
        return np.asarray(self.model.denormalise_spread("vorticity", w.std(axis=0, ddof=1)), np.float32)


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
