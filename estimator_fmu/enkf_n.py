"""Finite-size EnKF (EnKF-N, Bocquet 2011; dual form of Bocquet, Raanes & Hannart 2015).

The EnKF-N treats the forecast ensemble's own sampling error: the prior is the mixture over the
unknown true forecast covariance, which makes the analysis a deterministic square-root update of
an ensemble whose anomalies are inflated by the factor l that the data support. Notation of
:mod:`estimator_fmu.filters` (M members, N1 = M − 1): Af = A/√N1, Bm = (Y − ȳ) Wᵀ/√N1,
dy = W (y − ȳ) (whitened mean innovation).

* G = Bm Bmᵀ = V diag(λ) Vᵀ (M × M; λ padded with zeros: rank ≤ min(M − 1, d)).
* du_i = v_iᵀ Bm dy / √λ_i for λ_i > 0 (the innovation in the observed anomaly directions).
* Hyper-prior coefficients (DAPPER ``hyperprior_coeffs`` with g = 0): e_N = (M+1)/M,
  c_L = M/N1; mode correction m_c = √((e_N/c_L)^{I_KH}), I_KH = mean_i 1/(1 + λ_i) over all
  M eigenvalues; e_N ← x_N e_N/m_c, c_L ← x_N c_L m_c.
* Dual cost in l (prior-anomaly inflation):
  J(l) = Σ_i du_i² / (N1 (1 + l² λ_i)) + e_N / l² + c_L ln l²,
  minimised by Newton's method on J′ from l = 1 (DAPPER ``Newton_m``; a bounded scalar search if
  Newton leaves l > 0 or does not converge) — ``dual=True``. The default is DAPPER's default, the
  primal estimate: Newton on the weights w of J(w) = ½‖dy − √N1 Bmᵀ w‖² + ½ N1 c_L ln(e_N + wᵀw)
  (inverse Hessian V diag(1/(N1 λ + ζ))Vᵀ, ζ = N1 c_L/(e_N + wᵀw)), then l = √(N1/ζ(w_a)).
* Update with the inflated prior (A ← l A, Bm ← l Bm), D = diag(1/(1 + l² λ)):
  w = (l/√N1) (Vᵀ Bm dy ⊙ diag D)ᵀ Vᵀ (M weights), T = V D^{1/2} Vᵀ (symmetric square root),
  E_a = ξ̄ + (w + T) A_l with A_l = l √N1 Af = l (E − ξ̄): the ETKF of the inflated
  ensemble (l = 1: the plain ETKF). Deterministic: no observation perturbations.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.optimize as sopt

Array = np.ndarray


def hyperprior_coeffs(lam: Array, M: int, xN: float = 1.0) -> tuple[float, float]:
    """(e_N, c_L) of the EnKF-N hyper-prior with the mode correction (see module docstring);
    ``lam`` are the M eigenvalues of G = Bm Bmᵀ."""
    N1 = M - 1
    eN, cL = (M + 1.0) / M, M / N1
    I_KH = float(np.mean(1.0 / (1.0 + lam)))
    mc = math.sqrt((eN / cL) ** I_KH)
    return xN * eN / mc, xN * cL * mc


def dual_inflation(lam: Array, du2: Array, M: int, xN: float = 1.0) -> float:
    """The l minimising the dual cost J(l); ``lam`` (λ_i > 0) and ``du2`` (du_i²) of the observed
    anomaly directions, M the ensemble size (module docstring)."""
    N1 = M - 1
    eN, cL = hyperprior_coeffs(np.concatenate([lam, np.zeros(M - lam.size)]), M, xN)

    def J(l):
        return float(np.sum(du2 / (N1 * (1.0 + l * l * lam))) + eN / l**2 + cL * math.log(l * l))

    def Jp(l):
        return float(-2 * l * np.sum(lam * du2 / (N1 * (1 + l * l * lam) ** 2)) - 2 * eN / l**3 + 2 * cL / l)

    def Jpp(l):
        return float(8 * l * l * np.sum(lam**2 * du2 / (N1 * (1 + l * l * lam) ** 3))
                     - 2 * np.sum(lam * du2 / (N1 * (1 + l * l * lam) ** 2)) + 6 * eN / l**4 - 2 * cL / l**2)

    l, ok = 1.0, False
    for _ in range(100):
        g, h = Jp(l), Jpp(l)
        if not (math.isfinite(g) and math.isfinite(h)) or h <= 0:
            break
        step = g / h
        l -= step
        if not (l > 0 and math.isfinite(l)):
            break
        if abs(step) < 1e-6 * max(l, 1.0) or abs(g) < 1e-9:
            ok = True
            break
    if not ok:  # non-convex region or divergence: a bounded search of J itself
        l = float(sopt.minimize_scalar(lambda v: J(v), bounds=(1e-3, 1e3), method="bounded",
                                       options={"xatol": 1e-6}).x)
    return l


def primal_inflation(lam: Array, V: Array, Bm: Array, dy: Array, xN: float = 1.0) -> float:
    """DAPPER's default (primal, linearised) EnKF-N estimate of l: Newton on the weights w (M,)
    of J(w) = ½‖dy − √N1 Bmᵀ w‖² + ½ N1 c_L ln(e_N + wᵀw) with the inverse Hessian
    V diag(1/(N1 λ + ζ(w))) Vᵀ, ζ(w) = N1 c_L/(e_N + wᵀw), from w = 0 (stops when ‖J′‖ < 1e−7
    or ‖Δw‖ < 1e−4, at most 100 steps); then l = √(N1/ζ(w_a))."""
    M = Bm.shape[0]
    N1 = M - 1.0
    eN, cL = hyperprior_coeffs(lam, M, xN)
    Yw = math.sqrt(N1) * Bm  # DAPPER's whitened, unscaled observed anomalies
    g0 = Yw @ dy

    def zeta(w):
        return N1 * cL / (eN + w @ w)

    def Jp(w):
        return -(g0 - Yw @ (Yw.T @ w)) + w * zeta(w)

    w = np.zeros(M)
    J = Jp(w)
    dx = np.inf
    for _ in range(100):
        if not (np.linalg.norm(J) > 1e-7 and np.linalg.norm(dx) > 1e-4):
            break
        dx = (V / (N1 * lam + zeta(w))) @ (V.T @ J)
        w = w - dx
        J = Jp(w)
    return math.sqrt(N1 / zeta(w))


def enkf_n_update(Af: Array, Bm: Array, dy: Array, xN: float = 1.0, dual: bool = False
                  ) -> tuple[Array, float]:
    """Increment ΔE (M, n) of the EnKF-N analysis and its inflation l (module docstring); l from
    the primal estimate (:func:`primal_inflation`, DAPPER's default) or the dual
    (:func:`dual_inflation`)."""
    M = Bm.shape[0]
    N1 = M - 1.0
    G = Bm @ Bm.T
    lam, V = np.linalg.eigh(G)
    lam = np.clip(lam, 0.0, None)
    b = V.T @ (Bm @ dy)  # v_iᵀ Bm dy
    if dual:
        pos = lam > 1e-12 * max(float(lam.max()), 1e-300)
        l = dual_inflation(lam[pos], b[pos] ** 2 / lam[pos], M, xN)
    else:
        l = primal_inflation(lam, V, Bm, dy, xN)
    D = 1.0 / (1.0 + l * l * lam)
    w = l * ((b * D) @ V.T) / math.sqrt(N1)  # weights on the inflated anomalies A_l = l √N1 Af
    T = (V * np.sqrt(D)) @ V.T
    Al = l * math.sqrt(N1) * Af
    mu_inc = w @ Al
    A0 = Af * math.sqrt(N1)  # current anomalies E − ξ̄
    return mu_inc[None, :] + T @ Al - A0, l
