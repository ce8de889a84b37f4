"""The three stages: autoencoder, forecast f_W, process noise Q (MISSION §2)."""

from __future__ import annotations

import functools
import math

import numpy as np
import torch

from estimator_fmu.networks import NeuralODEStep

from .config import TrainConfig
from .data import Prepared
from .loop import Stage
from .losses import autoencoder_terms, forecast_terms, weighted_sum


def _to(batch: dict[str, torch.Tensor], device) -> dict[str, torch.Tensor]:
    return {k: v.to(device) for k, v in batch.items()}


def window_starts(T: int, W: int, rng: np.random.Generator) -> list[int]:
    """Starts of ⌈T/W⌉ + 1 windows of W consecutive snapshots that cover all T snapshots of a
    case: a random offset o ∈ [0, W), starts o − W + kW clipped to [0, T − W]. The count is fixed
    (so every epoch has the same number of steps); where the windows fall is random."""
    if not 3 <= W <= T:
        raise ValueError(f"window {W} for a case of {T} snapshots: need 3 ≤ window ≤ {T}")
    o = int(rng.integers(W))
    return [min(max(o - W + k * W, 0), T - W) for k in range(-(-T // W) + 1)]


def window_plan(lengths: list[int], W: int, per_batch: int, rng: np.random.Generator
                ) -> list[list[tuple[int, int]]]:
    """One epoch's batches: every case's windows (:func:`window_starts`), shuffled across cases,
    ``per_batch`` windows per optimizer step; items are (case index, start)."""
    items = [(i, s) for i, T in enumerate(lengths) for s in window_starts(int(T), W, rng)]
    order = rng.permutation(len(items))
    return [[items[j] for j in order[a:a + per_batch]] for a in range(0, len(items), per_batch)]


def cosine_factor(warmup: float, floor: float):
    """lr factor of global step k of K: linear warm-up over ``warmup`` · K steps, then a cosine
    from 1 down to ``floor``."""
    def f(k: int, K: int) -> float:
        w = int(warmup * K)
        if k < w:
            return (k + 1) / w
        t = (k - w) / max(K - w, 1)
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * t))
    return f


def _stack(cases: list[dict[str, torch.Tensor]], spans: list[tuple[int, int]]) -> dict[str, torch.Tensor]:
    return {k: torch.cat([c[k][a:b] for c, (a, b) in zip(cases, spans, strict=True)])
            for k in cases[0]}


def autoencoder_stage(cfg: TrainConfig, nets: dict, data: Prepared, device) -> Stage:
    """One batch = one whole training case (all its snapshots: the temporal term is exact), or
    with ``ae_window`` a few windows of consecutive snapshots from random cases. Validation is
    always over whole cases. A POD model trains in coefficient space (:mod:`.pod`)."""
    mods = {k: nets[k] for k in ("encoder", "decoder", "loads", "f_inv")}
    params = [p for m in mods.values() for p in m.parameters()]
    if cfg.ae_weight_decay > 0:
        opt = torch.optim.AdamW(params, lr=cfg.ae_lr, weight_decay=cfg.ae_weight_decay)
    else:
        opt = torch.optim.Adam(params, lr=cfg.ae_lr)
    noise = {"latent_noise": cfg.ae_latent_noise, "input_noise": cfg.ae_input_noise}
    gen = torch.Generator() if any(v > 0 for v in noise.values()) else None
    kin = bool(cfg.architecture["kinematics"])
    train = data.split["train"]
    w = cfg.ae_weights
    cases = {cid: data.tensors[cid] for cid in train + data.split["validation"]}
    if cfg.architecture.get("family", "conv") == "pod":
        from .pod import coefficient_case
        cases = {cid: coefficient_case(nets["decoder"], c) for cid, c in cases.items()}
    W = cfg.ae_window

    def batch_loss(idx: list):
        if W is not None:  # (case index, start) windows, stacked into one batch
            batch = _stack([cases[train[i]] for i, _ in idx], [(s, s + W) for _, s in idx])
            terms = autoencoder_terms(mods, _to(batch, device), kin, window=W, generator=gen, **noise)
            return weighted_sum(terms, w), {k: float(v.detach()) for k, v in terms.items()}
        total, terms_out = 0.0, {}
        for i in idx:
            terms = autoencoder_terms(mods, _to(cases[train[i]], device), kin, generator=gen, **noise)
            total = total + weighted_sum(terms, w) / len(idx)
            for k, v in terms.items():
                terms_out[k] = terms_out.get(k, 0.0) + float(v.detach()) / len(idx)
        return total, terms_out

    def val_loss():
        vals, agg = [], {}
        for cid in data.split["validation"]:
            terms = autoencoder_terms(mods, _to(cases[cid], device), kin)
            vals.append(float(weighted_sum(terms, w)))
            for k, v in terms.items():
                agg[k] = agg.get(k, 0.0) + float(v) / len(data.split["validation"])
        return float(np.mean(vals)), agg

    plan = None
    if W is not None:
        lengths = [int(cases[c]["cp"].shape[0]) for c in train]
        plan = functools.partial(_plan, lengths=lengths, W=W, per_batch=cfg.ae_batch_windows)
    lr_factor = cosine_factor(cfg.ae_warmup, cfg.ae_lr_floor) if cfg.ae_schedule == "cosine" else None
    return Stage("autoencoder", 0, mods, opt, len(train), batch_loss, val_loss,
                 cfg.ae_epochs, cfg.ae_patience, batch_size=1, plan=plan, lr_factor=lr_factor,
                 generator=gen)


def _plan(rng, *, lengths, W, per_batch):
    return window_plan(lengths, W, per_batch, rng)


@torch.no_grad()
def encode_case(nets: dict, case: dict[str, torch.Tensor], kinematics: bool, device,
                chunk: int = 50) -> torch.Tensor:
    out = []
    T = case["vorticity"].shape[0]
    for a in range(0, T, chunk):
        sl = {k: v[a:a + chunk].to(device) for k, v in case.items()}
        kin = torch.stack([sl["alpha"], sl["alpha_dot"]], 1) if kinematics else None
        out.append(nets["encoder"](sl["vorticity"][:, None], kin).cpu())
    return torch.cat(out, 0)


def forecast_start(xi: torch.Tensor, xi_und: torch.Tensor, cfg: TrainConfig) -> int:
    """First snapshot of the training window: ``fc_start_offset`` snapshots after the latent
    path first departs from the undisturbed one by more than ``fc_departure_tol`` of its
    largest departure over the case."""
    d = torch.linalg.vector_norm(xi - xi_und, dim=-1)
    dmax = float(d.max())
    if dmax <= 0:
        return 0
    dep = int(torch.nonzero(d > cfg.fc_departure_tol * dmax)[0, 0])
    return int(min(dep + cfg.fc_start_offset, xi.shape[0] - 3))


def latent_paths(nets: dict, data: Prepared, cfg: TrainConfig, device, ids: list[str]
                 ) -> tuple[dict[str, torch.Tensor], dict[str, int], torch.Tensor | None]:
    """ξ paths of ``ids``, their forecast starts and ξ_eq (encoded steady state or None)."""
    kin = bool(cfg.architecture["kinematics"])
    xi_eq = None
    if data.equilibrium is not None:
        xi_eq = encode_case(nets, data.equilibrium, kin, device)[0]
    paths, starts = {}, {}
    for cid in ids:
        xi = encode_case(nets, data.tensors[cid], kin, device)
        if cid in data.references:
            und = encode_case(nets, data.references[cid], kin, device)[: xi.shape[0]]
        elif xi_eq is not None:
            und = xi_eq.expand_as(xi)
        else:
            und = xi[:1].expand_as(xi)
        paths[cid], starts[cid] = xi, forecast_start(xi, und, cfg)
    return paths, starts, xi_eq


def windows(paths: dict[str, torch.Tensor], starts: dict[str, int], ids: list[str],
            length: int | None) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, L, n) windows from each case's start (padded, with a mask)."""
    segs = [paths[c][starts[c]:] if length is None else paths[c][starts[c]:starts[c] + length]
            for c in ids]
    L = max(s.shape[0] for s in segs)
    n = segs[0].shape[1]
    out = torch.zeros(len(segs), L, n)
    mask = torch.zeros(len(segs), L, dtype=torch.bool)
    for i, s in enumerate(segs):
        out[i, : s.shape[0]] = s
        mask[i, : s.shape[0]] = True
    return out, mask


def forecast_stage(cfg: TrainConfig, step: NeuralODEStep, paths, starts, xi_eq, data: Prepared,
                   device) -> Stage:
    opt = torch.optim.Adam(step.parameters(), lr=cfg.fc_lr)
    train = data.split["train"]
    w = dict(cfg.fc_weights)
    eq = None if xi_eq is None else xi_eq.to(device)
    if eq is None:
        w["equilibrium"] = 0.0
    val_w, val_m = windows(paths, starts, data.split["validation"], cfg.fc_window)
    val_w, val_m = val_w.to(device), val_m.to(device)

    def batch_loss(idx: list[int]):
        ww, mm = windows(paths, starts, [train[i] for i in idx], cfg.fc_window)
        terms = forecast_terms(step, ww.to(device), mm.to(device), eq)
        return weighted_sum(terms, w), {k: float(v.detach()) for k, v in terms.items()}

    def val_loss():
        terms = forecast_terms(step, val_w, val_m, eq)
        return float(weighted_sum(terms, w)), {k: float(v) for k, v in terms.items()}

    return Stage("forecast", 1, {"forecast": step}, opt, len(train), batch_loss, val_loss,
                 cfg.fc_epochs, cfg.fc_patience, batch_size=cfg.fc_cases_per_batch)


@torch.no_grad()
def one_step_residuals(step: NeuralODEStep, paths, starts, ids, device) -> np.ndarray:
    res = []
    for c in ids:
        xi = paths[c][starts[c]:].to(device)
        res.append((xi[1:] - step(xi[:-1])).cpu().double().numpy())
    return np.concatenate(res, 0)


def process_noise(step: NeuralODEStep, paths, starts, ids, device) -> tuple[np.ndarray, dict]:
    """Q = E[r rᵀ] of the one-step residuals r = ξ_{k+1} − f_W(ξ_k) on the validation windows
    (second moment: any mean bias counts as noise)."""
    r = one_step_residuals(step, paths, starts, ids, device)
    Q = r.T @ r / r.shape[0]
    return Q, {"source": "validation residuals", "definition": "E[r r^T], r = xi_{k+1} - f_W(xi_k) "
               "over each validation case's forecast window", "n_cases": len(ids),
               "n_residuals": int(r.shape[0]), "residual_mean": r.mean(0).tolist()}
