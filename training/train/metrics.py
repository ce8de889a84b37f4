"""Metrics of a trained model on one split (issue 13 §7) and the goals they are held to."""

from __future__ import annotations

import math

import numpy as np
import torch

from estimator_fmu.artifact import denormalise
from estimator_fmu.networks import LOADS_OUTPUTS

from .stages import encode_case, one_step_residuals

#: issue 24's goals for the v3 model (they replace issue 13's ε ≤ 0.10 and 3 % for C_L, C_D)
GOALS = {"epsilon_mean": 0.25, "cp_rmse_fraction_of_range": 0.03,
         "cl_cd_rmse_fraction_of_range": 0.02, "alpha_rmse_deg": 1.0,
         "rollout_final_error_below_latent_std": True}


@torch.no_grad()
def split_metrics(nets: dict, forecast, data, norm: dict, ids: list[str], kinematics: bool,
                  paths: dict, starts: dict, device) -> dict:
    eps_case, errs, trues = {}, {q: [] for q in ("cp", "cl", "cd", "alpha", "alpha_dot")}, \
        {q: [] for q in ("cp", "cl", "cd", "alpha", "alpha_dot")}
    col_sq, n_snap = None, 0  # per crop column: Σ over snapshots and rows of (ŵ − w)², normalised
    for cid in ids:
        case = data.tensors[cid]
        xi = encode_case(nets, case, kinematics, device)
        e = []
        for a in range(0, xi.shape[0], 50):
            w = case["vorticity"][a:a + 50].to(device)
            w_hat = nets["decoder"](xi[a:a + 50].to(device))[:, 0]
            e.append((torch.linalg.vector_norm((w - w_hat).flatten(1), dim=1)
                      / torch.linalg.vector_norm(w.flatten(1), dim=1).clamp_min(1e-30)).cpu())
            sq = ((w_hat - w).double() ** 2).sum(dim=(0, 1)).cpu()
            col_sq = sq if col_sq is None else col_sq + sq
            n_snap += int(w.shape[0]) * int(w.shape[1])
        eps_case[cid] = float(torch.cat(e).mean())
        loads = nets["loads"](xi.to(device)).cpu().double().numpy()
        for q, key in (("cp", "cp"), ("cl", "CL"), ("cd", "CD"), ("alpha", "alpha"),
                       ("alpha_dot", "alphadot")):
            pred = denormalise(norm, q, loads[:, LOADS_OUTPUTS[key]])
            true = data.raw[cid][q].astype(np.float64)
            true = true if q == "cp" else true[:, None]
            errs[q].append(pred - true)
            trues[q].append(true)
    E = {q: np.concatenate(v, 0) for q, v in errs.items()}
    Tr = {q: np.concatenate(v, 0) for q, v in trues.items()}
    rmse = {q: np.sqrt(np.mean(E[q] ** 2, axis=0)) for q in E}
    rng = {q: Tr[q].max(axis=0) - Tr[q].min(axis=0) for q in Tr}
    out = {
        "n_cases": len(ids), "cases": list(ids),
        "epsilon_mean": float(np.mean(list(eps_case.values()))), "epsilon_per_case": eps_case,
        "cp_rmse": rmse["cp"].tolist(), "cp_range": rng["cp"].tolist(),
        "cp_rmse_fraction_of_range": (rmse["cp"] / np.maximum(rng["cp"], 1e-30)).tolist(),
        # (nx,) mean squared decoder error per crop column, normalised vorticity (for observation_error)
        "vorticity_mse_per_column": (col_sq / max(n_snap, 1)).tolist() if col_sq is not None else [],
    }
    for q in ("cl", "cd", "alpha", "alpha_dot"):
        out[f"{q}_rmse"] = float(rmse[q][0])
        out[f"{q}_range"] = float(rng[q][0])
        out[f"{q}_rmse_fraction_of_range"] = float(rmse[q][0] / max(rng[q][0], 1e-30))
    out["alpha_rmse_deg"] = math.degrees(out["alpha_rmse"])
    # forecast: one-step and open-loop rollout to the end of each case's window
    r = one_step_residuals(forecast, paths, starts, ids, device)
    out["forecast_one_step_rmse"] = float(np.sqrt(np.mean(r ** 2)))
    allxi = torch.cat([paths[c] for c in ids]).double()
    std = float(torch.sqrt(allxi.var(0).sum()))
    finals, steps = rollout_finals(forecast, paths, starts, ids, device)
    out.update({"latent_std_norm": std, "rollout_final_error": finals, "rollout_steps": steps,
                "rollout_final_error_max": max(finals.values()),
                "rollout_final_error_mean": float(np.mean(list(finals.values())))})
    out["goals"] = goals(out)
    return out


@torch.no_grad()
def rollout_finals(forecast, paths: dict, starts: dict, ids: list[str], device="cpu"
                   ) -> tuple[dict[str, float], dict[str, int]]:
    """Open-loop rollout of each case from its window start to its last snapshot: the final
    latent error ‖ξ̂_end − ξ_end‖ and the step count per case. All cases run in one batch (one
    forecast call per step), each read off at its own length."""
    windows = [paths[c][starts[c]:].to(device) for c in ids]
    steps = {c: int(w.shape[0] - 1) for c, w in zip(ids, windows, strict=True)}
    x = torch.stack([w[0] for w in windows])
    at = {c: w[0] for c, w in zip(ids, windows, strict=True) if steps[c] == 0}
    for k in range(1, max(steps.values(), default=0) + 1):
        x = forecast(x)
        for i, c in enumerate(ids):
            if steps[c] == k:
                at[c] = x[i]
    finals = {c: float(torch.linalg.vector_norm(at[c] - w[-1])) for c, w in zip(ids, windows, strict=True)}
    return finals, steps


def observation_error(validation: dict, norm: dict) -> dict:
    """The pressure head's representation error on the validation split, per sensor, in the
    units the filter's observation noise applies (normalised Cp): mean squared error of
    Ĉp(E(ω, α, α̇)) against the stored Cp, i.e. (RMSE / normalisation std)². The estimator adds
    it to the sensor-noise variance (paper §3.1: R "commensurate with the decoder's
    reconstruction error"; a reduced model's error is far above the paper's 1e−4)."""
    rmse = np.asarray(validation["cp_rmse"], float)
    std = np.asarray(norm["cp"]["std"], float)
    if rmse.shape != std.shape:
        raise ValueError(f"cp_rmse has {rmse.size} sensors, normalisation {std.size}")
    out = {"cp_variance": ((rmse / std) ** 2).tolist(), "units": "normalised Cp (normalisation.cp)",
           "split": "validation", "n_cases": int(validation["n_cases"]),
           "definition": "per sensor: mean over the validation snapshots of (Cp_head(encoder(truth)) - Cp)^2 "
                         "/ std_cp^2; the estimator adds it to the sensor-noise variance"}
    col = validation.get("vorticity_mse_per_column")
    if col:  # the decoder's error on whole crop columns: what a vertical slice observes
        out["vorticity_variance_per_column"] = [float(v) for v in col]
        out["vorticity_units"] = "normalised vorticity (normalisation.vorticity)"
        out["vorticity_definition"] = ("per crop column: mean over the validation snapshots and the column's "
                                       "rows of (decoder(encoder(truth)) - omega)^2; the estimator adds it to "
                                       "noise_variance_vorticity on that column's slice nodes")
    return out


def goals(m: dict) -> dict:
    """Each goal of :data:`GOALS` → met or not (keys name the goal; the report recomputes them, so an
    older card is held to today's goals)."""
    e, cp, lcd = GOALS["epsilon_mean"], GOALS["cp_rmse_fraction_of_range"], GOALS["cl_cd_rmse_fraction_of_range"]
    return {
        f"epsilon_mean <= {e:g}": m["epsilon_mean"] <= e,
        f"cp_rmse <= {100 * cp:g}% of range (every sensor)": max(m["cp_rmse_fraction_of_range"]) <= cp,
        f"cl_rmse <= {100 * lcd:g}% of range": m["cl_rmse_fraction_of_range"] <= lcd,
        f"cd_rmse <= {100 * lcd:g}% of range": m["cd_rmse_fraction_of_range"] <= lcd,
        f"alpha_rmse <= {GOALS['alpha_rmse_deg']:g} deg": m["alpha_rmse_deg"] <= GOALS["alpha_rmse_deg"],
        "rollout final error < latent std (every case)":
            m["rollout_final_error_max"] < m["latent_std_norm"],
    }
