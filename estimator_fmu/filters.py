"""Stochastic ensemble Kalman filters in whitened coordinates (paper §2.3).

Notation (rows are members, M members, state dim n, observed dim d):

* ``E`` (M, n) ensemble, ``Af = (E - mean) / sqrt(M-1)`` its scaled anomalies, so that
  Σ_ξ^{1/2} Ξ̃ / sqrt(M-1) = Afᵀ;
* ``Y = h(E)`` (M, d), ``Bm = (Y - mean) Wᵀ / sqrt(M-1)`` with W = Σ_y^{-1/2}; the paper's
  ``B = Ỹ / sqrt(M-1)`` (d × M) is ``Bm.T``, Σ_YY = BmᵀBm and Σ_ξ^{1/2} Σ_ΞY = AfᵀBm;
* ``T`` (M, d) whitened innovations: row i = W (y* − h(ξⁱ) − ηⁱ), i.e. (ỹ − Ỹᵢ − η̃ᵢ)
  with η̃ᵢ ~ N(0, I_d) (paper Eq. (kalman_update)).

sEnKF  (Eq. kalman_gain_senkf):  K = Σ_ξ^{1/2} Σ_ΞY (Σ_YY + I_d)⁻¹ Σ_y^{-1/2}
                                   = Afᵀ Bm (BmᵀBm + I_d)⁻¹ W                   (d × d solve)
ES-EnKF (Eq. kalman_gain_etkf):  K = Σ_ξ^{1/2} Σ_ΞY [I_d − B(I_M + BᵀB)⁻¹Bᵀ] Σ_y^{-1/2}
                                   = Afᵀ (I_M + Bm Bmᵀ)⁻¹ Bm W                   (M × M solve)
Both give the same ξⁱ_a = ξⁱ + K (y* − h(ξⁱ) − ηⁱ) (Woodbury / push-through identity).
The Σ_ξ^{±1/2} whitening of the state cancels in the product, so it is never formed (the
ensemble covariance is singular whenever M ≤ n).

For d ≫ M, :attr:`Perturbations.ENSEMBLE` draws the M-vectors Bm η̃ᵢ directly as
N(0, Bm Bmᵀ) samples — the same law as projecting d-dimensional perturbations, at O(M²)
instead of O(M d) random numbers. It is not pathwise identical to OBSERVATION.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from .enkf_n import enkf_n_update
from .errors import (
    ConfigError,
    CycleError,
    NonFiniteEnsembleError,
    NonFiniteObservationError,
    ShapeError,
    SingularInnovationError,
)
from .models import HMM, Dynamics, Observation

Array = np.ndarray


class Variant(enum.Enum):
    """Which analysis formula: d-space (sEnKF), M-space (ES-EnKF) or chosen by d vs M."""

    SENKF = "senkf"
    ES_ENKF = "es_enkf"
    AUTO = "auto"

    def resolve(self, d: int, M: int) -> Variant:
        """AUTO → SENKF when d ≤ M, ES_ENKF when d > M (paper §2.3)."""
        if self is Variant.AUTO:
            return Variant.SENKF if d <= M else Variant.ES_ENKF
        return self


class Perturbations(enum.Enum):
    """Where the observation perturbations η are drawn (see module docstring)."""

    OBSERVATION = "observation"  # η̃ᵢ ~ N(0, I_d), paper Eq. (kalman_update)
    ENSEMBLE = "ensemble"  # Bm η̃ᵢ drawn as N(0, Bm Bmᵀ): same law, O(M²) draws (ES only)


class Inflation(enum.Enum):
    """How the forecast anomalies are inflated before the analysis: not at all (FIXED: only the
    constant ``EnKF.inflation`` of the analysis anomalies), by the finite-size EnKF-N's
    adaptive factor (ENKF_N: a deterministic square-root analysis, :mod:`estimator_fmu.enkf_n`;
    corrects sampling error, not model error) or by a factor estimated online from the
    innovations (INNOVATION, :func:`innovation_inflation`; corrects a too small Q)."""

    FIXED = "fixed"
    ENKF_N = "enkf_n"
    INNOVATION = "innovation"  # ρ² from the innovation statistics (Desroziers 2005; Miyoshi 2011)


# ---------------------------------------------------------------------------- pure functions
def gate(Y: Array, y: Array, R_var: Array, threshold: float) -> Array:
    """Readings to reject: the observed components j (y_j not NaN) whose innovation lies more
    than ``threshold`` predicted standard deviations from the forecast,
    |y_j − ȳ_j| > threshold · √(var_j(Y) + Σ_y,jj) (var with ddof 1 over the members of
    Y = h(E_{k|k−1})). ``threshold`` ≤ 0 rejects nothing. Non-finite readings (±inf, or values
    whose innovation overflows) are always rejected. Returns a bool mask of y's shape."""
    y = np.asarray(y, dtype=np.float64)
    observed = ~np.isnan(y)
    with np.errstate(over="ignore", invalid="ignore"):
        z = np.abs(y - Y.mean(axis=0)) / np.sqrt(Y.var(axis=0, ddof=1) + R_var)
    bad = observed & ~np.isfinite(z)
    if threshold > 0:
        bad |= observed & np.isfinite(z) & (z > threshold)
    return bad


def anomalies(X: Array) -> tuple[Array, Array]:
    """Ensemble mean (p,) and scaled anomalies (X − mean)/sqrt(M−1), shape (M, p)."""
    mu = X.mean(axis=0)
    return mu, (X - mu) * (1.0 / math.sqrt(X.shape[0] - 1))


def inflate(E: Array, factor: float) -> Array:
    """Multiplicative inflation of the anomalies: mean + factor (E − mean)."""
    if factor == 1.0:
        return E
    mu = E.mean(axis=0)
    return mu + factor * (E - mu)


def whiten(X: Array, W: Array) -> Array:
    """Rows of X times Σ_y^{-1/2}: W is a vector (diagonal Σ_y) or the matrix L⁻¹."""
    return X * W if W.ndim == 1 else X @ W.T


def draw_perturbations(rng: np.random.Generator, M: int, p: int, dtype, center: bool) -> Array:
    """Standard-normal (M, p) perturbations (rows are members).

    ``center`` is DAPPER's PertObs (``mean0`` with ``rescale=True``): the ensemble mean is
    removed and the centred rows are scaled by √(M/(M−1)), so that each member's perturbation
    keeps the variance 1 (centring alone leaves (M−1)/M): Σᵢ zᵢzᵢᵀ/M has expectation I_p and
    the ensemble mean is exactly 0. Used by both the observation-space draw (η̃ᵢ) and the
    ensemble-space ES path (zᵢ, mapped linearly, so the same holds for Bm η̃ᵢ).

    Always drawn in float64 (then cast) so float32 and float64 runs see the same numbers."""
    Z = rng.standard_normal((M, p)).astype(dtype, copy=False)
    if center:
        Z -= Z.mean(axis=0)
        Z *= math.sqrt(M / (M - 1.0))
    return Z


def innovation_inflation(rho2_b: float, dy: Array, Bm: Array, v_b: float,
                         bounds: tuple[float, float] = (1.0, 1e4)) -> float:
    """One update of the multiplicative prior-inflation ρ² from this cycle's innovations
    (Desroziers et al. 2005's consistency E[dyᵀdy] = ρ² tr(BmᵀBm) + d, in whitened units, with the
    scalar Gaussian filter of Miyoshi 2011): ρ²_o = (dyᵀdy − d)/tr(BmᵀBm) with variance
    v_o = (2/d)((ρ²_b tr(BmᵀBm) + d)/tr(BmᵀBm))²; ρ² = (v_o ρ²_b + v_b ρ²_o)/(v_o + v_b),
    clipped to ``bounds``. ``dy`` = W(y − ȳ) (d,), ``Bm`` the whitened scaled anomalies,
    ``v_b`` the variance allowed to ρ² per cycle (persistence forecast ρ²_b = ρ²_{k−1})."""
    d = dy.size
    tr = float(np.sum(Bm * Bm))
    if not (tr > 0 and math.isfinite(tr)):
        return rho2_b
    rho2_o = (float(dy @ dy) - d) / tr
    v_o = (2.0 / d) * ((rho2_b * tr + d) / tr) ** 2
    rho2 = (v_o * rho2_b + v_b * rho2_o) / (v_o + v_b)
    return float(np.clip(rho2, *bounds))


def senkf_gain(Af: Array, Bm: Array, W: Array) -> Array:
    """Kalman gain K (n × d) of Eq. (kalman_gain_senkf), literally in observation space."""
    d = Bm.shape[1]
    S = Bm.T @ Bm + np.eye(d, dtype=Bm.dtype)  # Σ_YY + I_d
    KW = sla.solve(S, Bm.T @ Af, assume_a="pos").T  # Σ_ξ^{1/2} Σ_ΞY (Σ_YY + I_d)^-1
    return KW * W if W.ndim == 1 else KW @ W


def es_enkf_gain(Af: Array, Bm: Array, W: Array) -> Array:
    """Kalman gain K (n × d) of Eq. (kalman_gain_etkf), literally (forms the d × d bracket)."""
    M, d = Bm.shape
    B = Bm.T  # the paper's B (d × M)
    inner = sla.solve(np.eye(M, dtype=B.dtype) + B.T @ B, B.T, assume_a="pos")
    KW = Af.T @ Bm @ (np.eye(d, dtype=B.dtype) - B @ inner)
    return KW * W if W.ndim == 1 else KW @ W


def _cho(S: Array, what: str) -> tuple:
    try:
        c = sla.cho_factor(S, lower=True, check_finite=False)
    except np.linalg.LinAlgError as err:
        raise SingularInnovationError(None, what, f"Cholesky failed ({err})") from err
    if not np.all(np.isfinite(c[0])) or np.min(np.abs(np.diag(c[0]))) <= 0:
        raise SingularInnovationError(None, what, "singular factor")
    return c


def senkf_update(Af: Array, Bm: Array, T: Array) -> Array:
    """Increment ΔE (M, n) = T (BmᵀBm + I_d)⁻¹ Bmᵀ Af: sEnKF, a d × d Cholesky solve."""
    d = Bm.shape[1]
    S = Bm.T @ Bm
    S.flat[:: d + 1] += 1.0
    c = _cho(S, "innovation matrix Σ_YY + I_d (d × d)")
    return T @ sla.cho_solve(c, Bm.T @ Af, check_finite=False)


def es_enkf_update(Af: Array, Bm: Array, T: Array) -> Array:
    """Increment ΔE (M, n) = (T Bmᵀ)(I_M + Bm Bmᵀ)⁻¹ Af: ES-EnKF, an M × M Cholesky solve."""
    M = Bm.shape[0]
    G = Bm @ Bm.T
    G.flat[:: M + 1] += 1.0
    c = _cho(G, "ensemble-space matrix I_M + BᵀB (M × M)")
    return (T @ Bm.T) @ sla.cho_solve(c, Af, check_finite=False)


def es_enkf_update_ensemble_noise(
    Af: Array, Bm: Array, dy: Array, rng: np.random.Generator, center: bool
) -> Array:
    """ES-EnKF increment with perturbations drawn in ensemble space (:class:`Perturbations`).

    ``dy`` (d,) is W (y* − mean(Y)). Row i of T Bmᵀ is
    dyᵀBmᵀ − sqrt(M−1) (Bm Bmᵀ)ᵢ − (Bm η̃ᵢ)ᵀ, and Bm η̃ᵢ ~ N(0, C), C = Bm Bmᵀ = V Λ Vᵀ,
    is drawn as V Λ^{1/2} Vᵀ zᵢ with zᵢ ~ N(0, I_M). The same eigen-decomposition gives
    (I_M + C)⁻¹ = V (1 + Λ)⁻¹ Vᵀ. Cost: one M × M × d product, no O(M d) random numbers.
    """
    M = Bm.shape[0]
    C = Bm @ Bm.T
    if not np.all(np.isfinite(np.diagonal(C))):
        raise NonFiniteEnsembleError(None, "observed ensemble Y = h(E)", "NaN/inf entries")
    lam, V = np.linalg.eigh(C)
    lam = np.clip(lam, 0.0, None)
    Z = draw_perturbations(rng, M, M, Bm.dtype, center)
    TB = (Bm @ dy)[None, :] - math.sqrt(M - 1.0) * C - (Z @ V * np.sqrt(lam)) @ V.T
    return ((TB @ V) / (1.0 + lam)) @ (V.T @ Af)


# ------------------------------------------------------------------------------- the filter
@dataclass
class CycleInfo:
    """What one analysis did: cycle index, variant used, number of assimilated components."""

    k: int
    variant: Variant | None
    d_used: int
    inflation: float = 1.0  # the EnKF-N's prior inflation l of this analysis (1 with Inflation.FIXED)


@dataclass
class FilterResult:
    """Output of :meth:`EnKF.assimilate`: means/stds (K+1, n) and optional ensembles."""

    mean: Array
    std: Array
    ensembles: list[Array] | None
    info: list[CycleInfo] = field(default_factory=list)


@dataclass
class EnKF:
    """Stochastic (perturbed-observation) EnKF with the paper's whitened gain.

    Parameters: ``variant`` (:class:`Variant`), ``inflation`` (multiplicative factor on the
    analysis anomalies, 1 = none), ``dtype`` (float32/float64), ``center_perturbations``
    (DAPPER's PertObs: remove the ensemble mean of η and rescale by √(M/(M−1)), see
    :func:`draw_perturbations`), ``perturbations``
    (:class:`Perturbations`). The random generator is passed to each call, never global.
    Hooks (optional, for diagnostics; they must not modify their arguments): ``on_forecast(Ef)``
    after every forecast, ``on_analysis(Ea, y)`` after every analysis.
    """

    variant: Variant = Variant.AUTO
    inflation: float = 1.0
    dtype: type = np.float64
    center_perturbations: bool = False
    perturbations: Perturbations = Perturbations.OBSERVATION
    adaptive: Inflation = Inflation.FIXED
    xN: float = 1.0  # EnKF-N hyper-prior certainty (DAPPER's xN; 1: fully agnostic)
    rho2_variance: float = 1e-3  # INNOVATION: variance v_b allowed to ρ² per cycle
    on_forecast: Callable[[Array], None] | None = None
    on_analysis: Callable[[Array, Array], None] | None = None

    def __post_init__(self):
        if not isinstance(self.variant, Variant):
            raise ConfigError("variant", self.variant, "a member of estimator_fmu.Variant")
        if not isinstance(self.perturbations, Perturbations):
            raise ConfigError("perturbations", self.perturbations, "a Perturbations member")
        if not isinstance(self.adaptive, Inflation):
            raise ConfigError("adaptive", self.adaptive, "a member of estimator_fmu.filters.Inflation")
        if not (np.isfinite(self.xN) and self.xN > 0):
            raise ConfigError("xN", self.xN, "a positive finite hyper-prior weight")
        if not (np.isfinite(self.inflation) and self.inflation > 0):
            raise ConfigError("inflation", self.inflation, "a positive finite factor")
        if not (np.isfinite(self.rho2_variance) and self.rho2_variance > 0):
            raise ConfigError("rho2_variance", self.rho2_variance, "a positive finite variance")
        self.rho2 = 1.0  # INNOVATION: the running ρ² (state of the filter, carried across cycles)
        self.dtype = np.dtype(self.dtype).type
        if self.dtype not in (np.float32, np.float64):
            raise ConfigError("dtype", self.dtype, "numpy.float32 or numpy.float64")

    # -- steps ------------------------------------------------------------------------------
    def forecast(self, E: Array, t: float, dyn: Dynamics, rng: np.random.Generator,
                 k: int | None = None) -> Array:
        """ξⁱ_{k|k-1} = f(ξⁱ_{k-1}, t) + wⁱ (paper Eq. (forecast))."""
        _check_ensemble(E, dyn.n, "E")
        Ef = np.asarray(dyn.f(E, t), dtype=self.dtype)
        if Ef.shape != E.shape:
            raise ShapeError("f(E, t)", Ef.shape, f"{E.shape} = (M, n)")
        if dyn.Q is not None:
            Ef = Ef + dyn.Q.sample(rng, E.shape[0], self.dtype)
        _check_finite(Ef, k, "forecast ensemble E_{k|k-1}")
        if self.on_forecast is not None:
            self.on_forecast(Ef)
        return Ef

    def analysis(self, E: Array, y: Array, obs: Observation, rng: np.random.Generator,
                 k: int | None = None) -> tuple[Array, CycleInfo]:
        """Analysis ensemble from forecast E and measurement y (NaN = missing component)."""
        Ea, info = self._analysis(E, y, obs, rng, k)
        if self.on_analysis is not None:
            self.on_analysis(Ea, y)
        return Ea, info

    def _analysis(self, E: Array, y: Array, obs: Observation, rng: np.random.Generator,
                  k: int | None = None) -> tuple[Array, CycleInfo]:
        M, n = _check_ensemble(E, None, "E")
        E = np.asarray(E, dtype=self.dtype)
        y = np.asarray(y, dtype=self.dtype)
        if y.shape != (obs.d,):
            raise ShapeError("y", y.shape, f"({obs.d},) = (d,)")
        observed = ~np.isnan(y)
        if np.any(np.isinf(y)):
            j = int(np.flatnonzero(np.isinf(y))[0])
            raise NonFiniteObservationError(k, "measurement y", f"component {j} is {y[j]}")
        if not observed.any():
            return E, CycleInfo(k if k is not None else -1, None, 0)
        Y = np.asarray(obs.h(E), dtype=self.dtype)
        if Y.shape != (M, obs.d):
            raise ShapeError("h(E)", Y.shape, f"({M}, {obs.d}) = (M, d)")
        idx = None if observed.all() else np.flatnonzero(observed)
        if idx is not None:
            Y, y = Y[:, idx], y[idx]
        d = Y.shape[1]
        variant = self.variant.resolve(d, M)
        l_used = 1.0
        try:
            W = obs.R.inv_sqrt(idx).astype(self.dtype)
            if self.adaptive is Inflation.ENKF_N:
                Ea, l_used = self._update_enkf_n(E, Y, y, W, k)
            elif self.adaptive is Inflation.INNOVATION:
                _check_finite(Y, k, "observed ensemble Y = h(E)")
                muY, Bm = anomalies(Y)
                dy = whiten((y - muY)[None, :], W)[0]
                self.rho2 = innovation_inflation(self.rho2, dy, whiten(Bm, W), self.rho2_variance)
                l_used = math.sqrt(self.rho2)
                E, Y = inflate(E, l_used), muY + l_used * (Y - muY)  # Y by linearity: h not re-run
                Ea = self._update(E, Y, y, W, variant, rng)
            else:
                Ea = self._update(E, Y, y, W, variant, rng)
        except CycleError as err:
            raise type(err)(k, err.quantity, err.detail) from err
        Ea = inflate(Ea, self.inflation)
        _check_finite(Ea, k, "analysis ensemble E_k")
        return Ea, CycleInfo(k if k is not None else -1, variant, d, l_used)

    def _update_enkf_n(self, E, Y, y, W, k) -> tuple[Array, float]:
        M = E.shape[0]
        _check_finite(Y, k, "observed ensemble Y = h(E)")
        _, Af = anomalies(E)
        muY, Bm = anomalies(Y)
        Bm = whiten(Bm, W)
        dy = whiten((y - muY)[None, :], W)[0]
        dE, l = enkf_n_update(Af, Bm, dy, self.xN)
        if not math.isfinite(l):
            raise NonFiniteEnsembleError(k, "EnKF-N inflation l", f"{l} (M = {M})")
        return E + dE, l

    def _update(self, E, Y, y, W, variant, rng) -> Array:
        M = E.shape[0]
        _, Af = anomalies(E)
        muY = Y.mean(axis=0)
        Bm = Y - muY  # then scaled in place: Bm = (Y − μ_Y) Wᵀ / sqrt(M−1)
        s = 1.0 / math.sqrt(M - 1)
        if W.ndim == 1:
            Bm *= W * s
        else:
            Bm = (Bm @ W.T) * s
        fast = variant is Variant.ES_ENKF and self.perturbations is Perturbations.ENSEMBLE
        if fast:
            dy = whiten((y - muY)[None, :], W)[0]
            dE = es_enkf_update_ensemble_noise(Af, Bm, dy, rng, self.center_perturbations)
        else:
            _check_finite(Y, None, "observed ensemble Y = h(E)")
            Z = draw_perturbations(rng, M, Y.shape[1], self.dtype, self.center_perturbations)
            T = whiten(y[None, :] - Y, W) - Z  # W(y* − h(ξⁱ) − ηⁱ), Wηⁱ = η̃ⁱ
            update = senkf_update if variant is Variant.SENKF else es_enkf_update
            dE = update(Af, Bm, T)
        return E + dE

    def cycle(self, E: Array, y: Array | None, hmm: HMM, k: int, rng: np.random.Generator
              ) -> tuple[Array, CycleInfo]:
        """Forecast from cycle k−1 to k, then assimilate y_k (None or all-NaN: forecast only)."""
        Ef = self.forecast(E, hmm.time(k - 1), hmm.dynamics, rng, k)
        if y is None:
            return Ef, CycleInfo(k, None, 0)
        return self.analysis(Ef, y, hmm.observation, rng, k)

    def assimilate(self, hmm: HMM, ys: Sequence[Array] | Array, M: int,
                   rng: np.random.Generator, E0: Array | None = None,
                   keep_ensembles: bool = False) -> FilterResult:
        """Run cycles k = 1..K with measurements ``ys[k-1]``; returns means/stds (K+1, n)."""
        self.rho2 = 1.0
        E = hmm.initial.sample(rng, M, self.dtype) if E0 is None else np.asarray(E0, self.dtype)
        _check_ensemble(E, hmm.dynamics.n, "E0")
        means, stds, infos = [E.mean(0)], [E.std(0, ddof=1)], []
        ens = [E] if keep_ensembles else None
        for k, y in enumerate(ys, start=1):
            E, info = self.cycle(E, y, hmm, k, rng)
            means.append(E.mean(0))
            stds.append(E.std(0, ddof=1))
            infos.append(info)
            if keep_ensembles:
                ens.append(E)
        return FilterResult(np.array(means), np.array(stds), ens, infos)


def _check_ensemble(E: Array, n: int | None, name: str) -> tuple[int, int]:
    E = np.asarray(E)
    if E.ndim != 2 or E.shape[0] < 2 or (n is not None and E.shape[1] != n):
        want = "(M, n) with M >= 2" if n is None else f"(M, {n}) = (M, n) with M >= 2"
        raise ShapeError(name, E.shape, want)
    return E.shape


def _check_finite(X: Array, k: int | None, quantity: str) -> None:
    if not np.all(np.isfinite(X)):
        bad = np.argwhere(~np.isfinite(X))[0]
        raise NonFiniteEnsembleError(k, quantity, f"NaN/inf at member {bad[0]}, component "
                                     f"{bad[1] if bad.size > 1 else 0}")
