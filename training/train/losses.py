"""Loss terms of the autoencoder and the forecast (MISSION §2; every term a mean of squares).

Autoencoder, on one whole case (T snapshots, normalised units)::

    L = β_ω ‖ω − ω̂‖² + β_Cp ‖Cp − Ĉp‖² + β_L ‖C_L − Ĉ_L‖² + β_D ‖C_D − Ĉ_D‖²
        + β_α ‖α̃ − α̃̂‖² + β_α̇ ‖α̃̇ − α̃̇̂‖² + β_ξ ‖ξ − F_inv(Ĉp)‖² + β_t ‖ξ_{t+1} − 2ξ_t + ξ_{t−1}‖²

Forecast: 1·rollout + 100·one-step + 100·equilibrium.
"""

from __future__ import annotations

import torch

from estimator_fmu.networks import LOADS_OUTPUTS


def mse(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.mean((a - b) ** 2)


def temporal_smoothness(xi: torch.Tensor) -> torch.Tensor:
    """mean over t = 1..T−2 and components of (ξ_{t+1} − 2ξ_t + ξ_{t−1})² for ξ (T, n), or for
    windows ξ (B, T, n) of consecutive snapshots (second differences within each window only)."""
    if xi.shape[-2] < 3:
        return xi.new_zeros(())
    d2 = xi[..., 2:, :] - 2.0 * xi[..., 1:-1, :] + xi[..., :-2, :]
    return torch.mean(d2 ** 2)


def loads_targets(batch: dict) -> torch.Tensor:
    """(T, 15) targets in the loads head's order [Cp(11), C_L, C_D, α̃, α̃̇]."""
    return torch.cat([batch["cp"], batch["cl"][:, None], batch["cd"][:, None],
                      batch["alpha"][:, None], batch["alpha_dot"][:, None]], dim=1)


def autoencoder_terms(nets: dict, batch: dict, kinematics: bool, window: int | None = None, *,
                      latent_noise: float = 0.0, input_noise: float = 0.0,
                      generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
    """Every unweighted term on one batch (a dict of normalised tensors, first dim = time).

    ``window``: the batch is B windows of ``window`` consecutive snapshots each, stacked (the
    temporal term then runs within each window). A batch with ``pod_q`` (normalised POD
    coefficients) and ``pod_residual`` (‖ω − μ − Vᵀq‖² per snapshot) instead of ``vorticity``
    is a POD model's: the encoder reads the coefficients and the vorticity term is computed in
    coefficient space, equal to the field's MSE because the basis is orthonormal
    (:meth:`estimator_fmu.networks.PODDecoder.coefficient_mse`).

    Regularisation (training only; 0 = off): ``input_noise`` adds N(0, σ²) to the encoder's input
    (the normalised field or the normalised POD coefficients) and ``latent_noise`` to ξ before the
    decoder and the heads, so they are fitted on a neighbourhood of the encoded path (where an
    ensemble's members lie) rather than on the path alone; the observability and temporal terms
    keep the clean ξ. The draws come from ``generator``."""
    kin = torch.stack([batch["alpha"], batch["alpha_dot"]], dim=1) if kinematics else None

    def noisy(x: torch.Tensor, std: float) -> torch.Tensor:
        if std <= 0:
            return x
        return x + std * torch.randn(x.shape, generator=generator, dtype=x.dtype).to(x.device)

    if "pod_q" in batch:
        xi = nets["encoder"].from_coefficients(noisy(batch["pod_q"], input_noise), kin)
        xi_d = noisy(xi, latent_noise)
        vort = nets["decoder"].coefficient_mse(xi_d, batch["pod_q"], batch["pod_residual"])
    else:
        omega = batch["vorticity"][:, None]
        xi = nets["encoder"](noisy(omega, input_noise), kin)
        xi_d = noisy(xi, latent_noise)
        vort = mse(nets["decoder"](xi_d), omega)
    loads_hat = nets["loads"](xi_d)
    target = loads_targets(batch)
    cp_hat = loads_hat[:, LOADS_OUTPUTS["cp"]]
    terms = {"vorticity": vort}
    for name, key in (("cp", "cp"), ("cl", "CL"), ("cd", "CD"), ("alpha", "alpha"),
                      ("alpha_dot", "alphadot")):
        s = LOADS_OUTPUTS[key]
        terms[name] = mse(loads_hat[:, s], target[:, s])
    terms["observability"] = mse(xi, nets["f_inv"](cp_hat))
    terms["temporal"] = temporal_smoothness(xi if window is None else xi.reshape(-1, window, xi.shape[1]))
    return terms


def weighted_sum(terms: dict[str, torch.Tensor], weights: dict[str, float]) -> torch.Tensor:
    return sum(float(weights[k]) * v for k, v in terms.items())


def rollout(step, xi0: torch.Tensor, n_steps: int) -> torch.Tensor:
    """(B, n) → (B, n_steps + 1, n): ξ0, f(ξ0), f(f(ξ0)), …"""
    out = [xi0]
    x = xi0
    for _ in range(n_steps):
        x = step(x)
        out.append(x)
    return torch.stack(out, dim=1)


def forecast_terms(step, paths: torch.Tensor, mask: torch.Tensor, xi_eq: torch.Tensor | None
                   ) -> dict[str, torch.Tensor]:
    """Terms on latent windows ``paths`` (B, L, n) whose valid snapshots ``mask`` (B, L) marks
    (a window starts at its forecast start; padding after the case's end is masked out).

    rollout: mean squared error of the open-loop rollout from each window's first state;
    one-step: of f(ξ_k) vs ξ_{k+1} over valid pairs; equilibrium: ‖f(ξ_eq) − ξ_eq‖² (zero
    when ``xi_eq`` is None: no steady equilibrium)."""
    B, L, n = paths.shape
    pred = rollout(step, paths[:, 0], L - 1)
    m = mask.to(paths.dtype)
    err = ((pred - paths) ** 2).mean(dim=2)
    roll = (err[:, 1:] * m[:, 1:]).sum() / m[:, 1:].sum().clamp_min(1.0)
    one = step(paths[:, :-1].reshape(-1, n)).reshape(B, L - 1, n)
    pair = m[:, 1:] * m[:, :-1]
    one_err = (((one - paths[:, 1:]) ** 2).mean(dim=2) * pair).sum() / pair.sum().clamp_min(1.0)
    if xi_eq is None:
        eq = paths.new_zeros(())
    else:
        eq = mse(step(xi_eq[None]), xi_eq[None])
    return {"rollout": roll, "one_step": one_err, "equilibrium": eq}
