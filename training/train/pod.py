"""The POD basis of the ``pod`` decoder family (POD-DL-ROM, Fresca & Manzoni, CMAME 2022) and the
autoencoder's data in coefficient space.

* :func:`pod_basis` — mean-centred POD of the training split's normalised vorticity: mean μ,
  orthonormal modes V (N, P), coefficient scales s (the coefficients' standard deviations);
  seeded randomized SVD (range finder with power iterations), a few seconds for 70 cases.
* :func:`coefficient_case` — a case with ``vorticity`` replaced by its normalised coefficients
  ``pod_q`` = V(ω − μ)/s and the squared projection residual ``pod_residual``: the autoencoder
  then trains on MLPs only (the field loss is the coefficient loss plus that constant).
* :func:`projection_error` — ε of the projection alone against the number of modes (the floor
  of the family).
* :func:`basis_for` — the basis of a training run, computed once and kept in the work folder
  (so a resumed run uses the very same basis).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .checkpoint import load_checkpoint, save_checkpoint


def _matrix(fields: list[torch.Tensor], stride: int) -> torch.Tensor:
    return torch.cat([f[::stride].reshape(f[::stride].shape[0], -1) for f in fields]).to(torch.float32)


@torch.no_grad()
def pod_basis(fields: list[torch.Tensor], n_modes: int, *, stride: int = 1, oversample: int = 30,
              power_iters: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    """POD of the snapshots ``fields`` (each (T, ny, nx); every ``stride``-th snapshot used),
    mean-centred: {mean (P,), modes (N, P) orthonormal rows, scale (N,), singular (N,),
    energy_total}. ``scale`` = singular value / √(snapshots): the coefficients' std."""
    X = _matrix(fields, stride)
    M, P = X.shape
    if not 1 <= n_modes <= min(M, P):
        raise ValueError(f"n_modes {n_modes}: need 1 ≤ n_modes ≤ min(snapshots {M}, nodes {P})")
    mean = X.double().mean(0)
    X -= mean.to(X.dtype)
    k = min(n_modes + oversample, M, P)
    g = torch.Generator().manual_seed(int(seed))
    Y = X @ torch.randn(P, k, generator=g)
    for _ in range(power_iters):
        Qy = torch.linalg.qr(Y).Q
        Z = torch.linalg.qr(X.T @ Qy).Q
        Y = X @ Z
    Qy = torch.linalg.qr(Y).Q
    _, S, Vt = torch.linalg.svd((Qy.T @ X).double(), full_matrices=False)  # (k, P), rows orthonormal
    modes, S = Vt[:n_modes], S[:n_modes]
    energy = sum(float(torch.sum(X[a:a + 1024].double() ** 2)) for a in range(0, M, 1024))
    return {"mean": mean.float(), "modes": modes.float().contiguous(),
            "scale": (S / np.sqrt(M)).clamp_min(1e-12).float(), "singular": S.float(),
            "energy_total": torch.tensor(energy), "n_snapshots": torch.tensor(M)}


@torch.no_grad()
def coefficient_case(decoder, case: dict[str, torch.Tensor], chunk: int = 64) -> dict[str, torch.Tensor]:
    """``case`` with ``vorticity`` (T, ny, nx) replaced by ``pod_q`` (T, N), its normalised POD
    coefficients on ``decoder``'s basis, and ``pod_residual`` (T,) = ‖ω − μ − (s ⊙ q) V‖²."""
    qs, rs = [], []
    w = case["vorticity"]
    for a in range(0, w.shape[0], chunk):
        flat = w[a:a + chunk].reshape(w[a:a + chunk].shape[0], -1).to(decoder.mean)
        q = decoder.project(flat)
        r = (flat - decoder.mean) - (q * decoder.scale) @ decoder.modes
        qs.append(q)
        rs.append(torch.sum(r.double() ** 2, dim=1).float())
    out = {k: v for k, v in case.items() if k != "vorticity"}
    out["pod_q"], out["pod_residual"] = torch.cat(qs), torch.cat(rs)
    return out


@torch.no_grad()
def projection_error(basis: dict[str, torch.Tensor], fields: list[torch.Tensor], n_modes: list[int]
                     ) -> dict[int, float]:
    """ε of the projection on the first k modes, for each k in ``n_modes``: the mean over all
    snapshots of ‖ω − μ − V_kᵀV_k(ω − μ)‖ / ‖ω‖ (the metric of ``latentgust train report``)."""
    mean, modes = basis["mean"].double(), basis["modes"].double()
    if max(n_modes) > modes.shape[0] or min(n_modes) < 0:
        raise ValueError(f"n_modes {n_modes}: the basis has {modes.shape[0]} modes")
    sums = {k: 0.0 for k in n_modes}
    count = 0
    for f in fields:
        X = f.reshape(f.shape[0], -1).double()
        c = (X - mean) @ modes.T
        tot = torch.sum((X - mean) ** 2, 1)
        norm = torch.linalg.vector_norm(X, dim=1).clamp_min(1e-30)
        cum = torch.cumsum(c ** 2, 1)
        for k in n_modes:
            res = tot - (cum[:, k - 1] if k > 0 else 0.0)
            sums[k] += float(torch.sum(torch.sqrt(res.clamp_min(0.0)) / norm))
        count += X.shape[0]
    return {k: v / count for k, v in sums.items()}


def basis_for(fields: list[torch.Tensor], n_modes: int, path: Path, key: str, seed: int = 0
              ) -> dict[str, torch.Tensor]:
    """The run's basis: read from ``path`` when it was written for ``key`` (the run's digest),
    else computed (:func:`pod_basis`, every snapshot) and written there atomically."""
    state = load_checkpoint(path)
    if state is not None and state.get("key") == key:
        return {k: v for k, v in state.items() if k != "key"}
    basis = pod_basis(fields, n_modes, seed=seed)
    save_checkpoint(path, {"key": key, **basis})
    return basis
