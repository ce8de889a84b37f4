"""Calibration scores of a Gaussian predictive estimate (mean μ, reported σ) against the truth x
(issue 25). Pure functions of arrays; the cosim summary and ``experiments metrics`` pool them.

* coverage(k) = share of cycles with |μ − x| ≤ k σ (k = 1, 2; a calibrated Gaussian: 68.3 %, 95.4 %);
* spread–skill ratio = RMS(σ) / RMSE(μ) (1 when the reported spread matches the error);
* CRPS of N(μ, σ²) at x (Gneiting & Raftery 2007): σ [z (2Φ(z) − 1) + 2φ(z) − 1/√π], z = (x − μ)/σ;
* PIT = Φ(z), whose histogram is the rank histogram of the Gaussian predictive (flat when calibrated;
  U-shaped: σ too small; ∩-shaped: too large).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import erf

#: x₀ of the gust's centre at t₀ (solver_fmu.config.GustConfig default) and U∞ = 1
GUST_X0 = -0.8
GUST_WINDOW = 0.5  # c/U∞ after the gust reaches the leading edge (issue 25 §3)
PIT_BINS = 10


def gust_window(t: np.ndarray, t0: float, x0: float = GUST_X0, length: float = GUST_WINDOW) -> np.ndarray:
    """Mask of the times in [t_LE, t_LE + length], t_LE = t₀ + (0 − x₀)/U∞ (the gust at the leading edge)."""
    t_le = t0 - x0
    return (np.asarray(t) >= t_le) & (np.asarray(t) <= t_le + length)


def sums(mean, std, truth) -> dict:
    """Additive sums over cycles (pool by adding, then :func:`finish`): n, Σd², Σσ², Σ CRPS, inside ±1σ/±2σ,
    PIT histogram counts."""
    mu, s, x = (np.asarray(a, np.float64).ravel() for a in (mean, std, truth))
    d = mu - x
    with np.errstate(divide="ignore", invalid="ignore"):
        z = np.where(s > 0, (x - mu) / s, np.sign(x - mu) * np.inf)
    cdf = 0.5 * (1.0 + erf(z / math.sqrt(2.0)))
    pdf = np.exp(-0.5 * np.where(np.isfinite(z), z, 0.0) ** 2) / math.sqrt(2 * math.pi) * np.isfinite(z)
    crps = np.where(s > 0, s * (np.where(np.isfinite(z), z, 0.0) * (2 * cdf - 1) + 2 * pdf - 1 / math.sqrt(math.pi)),
                    np.abs(d))
    hist = np.histogram(np.clip(cdf, 0.0, 1.0), bins=PIT_BINS, range=(0.0, 1.0))[0]
    return {"n": int(d.size), "sse": float(np.sum(d**2)), "ssv": float(np.sum(s**2)), "crps": float(np.sum(crps)),
            "in1": int(np.sum(np.abs(d) <= s)), "in2": int(np.sum(np.abs(d) <= 2 * s)), "pit": hist.tolist()}


def add(a: dict | None, b: dict) -> dict:
    if a is None:
        return dict(b, pit=list(b["pit"]))
    out = {k: a[k] + b[k] for k in ("n", "sse", "ssv", "crps", "in1", "in2")}
    out["pit"] = [u + v for u, v in zip(a["pit"], b["pit"], strict=True)]
    return out


def finish(s: dict) -> dict:
    """coverage_1sigma, coverage_2sigma, spread_skill, crps (mean), rmse, pit (shares per bin)."""
    n = s["n"]
    if not n:
        return {"coverage_1sigma": float("nan"), "coverage_2sigma": float("nan"), "spread_skill": float("nan"),
                "crps": float("nan"), "rmse": float("nan"), "pit": [float("nan")] * PIT_BINS}
    rmse = math.sqrt(s["sse"] / n)
    return {"coverage_1sigma": s["in1"] / n, "coverage_2sigma": s["in2"] / n,
            "spread_skill": math.sqrt(s["ssv"] / n) / rmse if rmse > 0 else float("inf"),
            "crps": s["crps"] / n, "rmse": rmse, "pit": [c / n for c in s["pit"]]}
