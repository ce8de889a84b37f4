"""The whole training run: data → autoencoder → forecast → Q → metrics → model folder.

    from training.train import pipeline
    pipeline.train("data/paper", "cpu-v3", "models/latentgust-cpu-v3")

Checkpoints and the JSON-lines log live in ``<out>.work/``; the same call resumes.
"""

from __future__ import annotations

import datetime
import hashlib
import os
import platform
import shutil
import time
from pathlib import Path

import torch

from estimator_fmu.artifact import TrainedModel, save_model
from estimator_fmu.networks import NeuralODEStep, build_networks, set_pod_basis

from .config import TrainConfig, get_config
from .data import prepare
from .errors import TrainConfigError
from .loop import Log, run_stage
from .metrics import observation_error, split_metrics
from .stages import autoencoder_stage, forecast_stage, latent_paths, process_noise

STAGES = ("autoencoder", "forecast", "noise", "all")
NOISE_UNITS = ("The estimator's noise variances apply in the normalised units of each output: "
               "Cp_n = (Cp - cp.mean) / cp.std per sensor (a Cp_n variance of 1e-4 is a physical "
               "variance of 1e-4 * cp.std**2), C_L and C_D likewise with their mean/std, "
               "omega_n = omega / vorticity.scale (variance * scale**2 physical), "
               "alpha~ = 2 (alpha - low) / (high - low) - 1 (variance * ((high - low) / 2)**2). "
               "Q is in latent units.")


def software_version() -> str:
    try:
        from importlib.metadata import version
        return version("latentgust")
    except Exception:  # noqa: BLE001 - not installed
        return "unknown"


def pick_device(cfg: TrainConfig) -> torch.device:
    if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()):
        if not torch.cuda.is_available():
            raise TrainConfigError("device", "cuda", "a visible CUDA device")
        return torch.device("cuda")
    return torch.device("cpu")


def work_dir(out: Path) -> Path:
    return out.with_name(out.name + ".work")


def train(data: str | os.PathLike, config: str | TrainConfig, out: str | os.PathLike, *,
          stage: str = "all", fresh: bool = False, progress: bool = True,
          allow_incomplete: bool = False, note: str = "") -> Path:
    """Train (or resume) and write the model folder ``out`` (for stage ``noise``/``all``).
    ``note``: free text kept as the card's ``note`` (provenance a person should read)."""
    if stage not in STAGES:
        raise TrainConfigError("stage", stage, f"one of {STAGES}")
    cfg = get_config(config)
    out = Path(out)
    work = work_dir(out)
    if fresh and work.exists():
        shutil.rmtree(work)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = pick_device(cfg)
    t_start = time.monotonic()
    prep = prepare(data, cfg.max_train_cases, allow_incomplete, cfg.split_seed, progress)
    t_data = time.monotonic() - t_start
    first = prep.tensors[prep.split["train"][0]]
    cfg = cfg.with_grid(tuple(first["vorticity"].shape[1:]), first["cp"].shape[1])
    digest = hashlib.sha256(f"{cfg.digest()}|{prep.dataset_block['digest']}|"
                            f"{sorted(prep.split.items())}".encode()).hexdigest()[:16]
    log = Log(work / "log.jsonl")
    nets = {k: m.to(device) for k, m in build_networks(cfg.architecture, seed=cfg.seed).items()}
    kin = bool(cfg.architecture["kinematics"])
    pod_info = None
    if cfg.architecture.get("family", "conv") == "pod":  # the basis first: the encoder reads it
        from .pod import basis_for
        t_pod = time.monotonic()
        basis = basis_for([prep.tensors[c]["vorticity"] for c in prep.split["train"]],
                          int(cfg.architecture["pod_modes"]), work / "pod_basis.pt", digest, cfg.seed)
        set_pod_basis(nets["decoder"], basis["mean"], basis["modes"], basis["scale"])
        S2 = basis["singular"].double() ** 2
        pod_info = {"n_modes": int(S2.numel()), "n_snapshots": int(basis["n_snapshots"]),
                    "energy_fraction": float(S2.sum() / basis["energy_total"]),
                    "source": "train split, every snapshot, mean-centred normalised vorticity; "
                              "seeded randomized SVD (training.train.pod)",
                    "time_s": time.monotonic() - t_pod}
    ae = run_stage(autoencoder_stage(cfg, nets, prep, device), work / "autoencoder.pt",
                   seed=cfg.seed, digest=digest, interval_s=cfg.checkpoint_interval_s, log=log,
                   progress=progress)
    if stage == "autoencoder":
        return work
    for m in nets.values():
        m.eval().requires_grad_(False)
    nets["rhs"].requires_grad_(True)
    ids = prep.split["train"] + prep.split["validation"] + prep.split["test"]
    paths, starts, xi_eq = latent_paths(nets, prep, cfg, device, ids)
    dt = prep.dataset_block["dt_store"]
    threads = torch.get_num_threads()
    if device.type == "cpu":
        torch.set_num_threads(cfg.fc_threads)
    step = NeuralODEStep(nets["rhs"], dt, cfg.integrator).to(device)
    fc = run_stage(forecast_stage(cfg, step, paths, starts, xi_eq, prep, device),
                   work / "forecast.pt", seed=cfg.seed, digest=digest,
                   interval_s=cfg.checkpoint_interval_s, log=log, progress=progress)
    if stage == "forecast":
        return work
    step.eval().requires_grad_(False)
    torch.set_num_threads(threads)
    t_q = time.monotonic()
    Q, q_info = process_noise(step, paths, starts, prep.split["validation"], device)
    metrics = {s: split_metrics(nets, step, prep, prep.norm, prep.split[s], kin, paths, starts,
                                device) for s in ("validation", "test")}
    t_q = time.monotonic() - t_q
    xi_eq_np = (xi_eq if xi_eq is not None else paths[prep.split["train"][0]][0]).double().numpy()
    cpu = {k: m.to("cpu") for k, m in nets.items()}
    card = make_card(cfg, prep, ae, fc, q_info, metrics, starts, xi_eq is not None, t_data, t_q,
                     device, dt)
    if pod_info is not None:
        card["training"]["pod_basis"] = pod_info
    if note:
        card["note"] = str(note)
    model = TrainedModel(card=card, encoder=cpu["encoder"], decoder=cpu["decoder"],
                         loads=cpu["loads"], f_inv=cpu["f_inv"], forecast=step.to("cpu"), Q=Q,
                         xi_eq=xi_eq_np)
    save_model(out, model, card)
    shutil.copy(work / "log.jsonl", out / "log.jsonl")
    from .report import plot_curves  # matplotlib is a dependency: a failure here is a bug, not an option

    plot_curves(card, out / "training_curves.png")
    return out


def make_card(cfg, prep, ae, fc, q_info, metrics, starts, has_eq, t_data, t_q, device, dt) -> dict:
    obs_error = observation_error(metrics["validation"], prep.norm)
    metrics = {s: {k: v for k, v in m.items() if k != "vorticity_mse_per_column"} for s, m in metrics.items()}
    hw = {"machine": platform.machine(), "processor": platform.processor() or platform.machine(),
          "cpu_count": os.cpu_count(), "device": str(device)}
    if device.type == "cuda":
        hw["gpu"] = torch.cuda.get_device_name(device)
    arch = dict(cfg.architecture)
    return {
        "schema_version": 1,
        "name": f"latentgust-{cfg.name}",
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "software_version": software_version(),
        "config": cfg.to_dict(),
        "architecture": arch,
        "dataset": dict(prep.dataset_block),
        "split": {"seed": cfg.split_seed, **{k: list(v) for k, v in prep.split.items()},
                  "rule": "dataset train split; dataset test split halved at random "
                          "(default_rng([split_seed, 13])) into validation and test"},
        "grid": prep.grid,
        "normalisation": prep.norm,
        "forecast": {"dt": dt, "integrator": cfg.integrator,
                     "window_start": {k: int(v) for k, v in starts.items()},
                     "equilibrium_term": has_eq, "equilibrium_note": prep.equilibrium_note},
        "process_noise": q_info,
        "observation_error": obs_error,
        "initial_latent": {"source": ("encoded steady undisturbed reference" if has_eq else
                                      "first snapshot of the first training case (no steady reference)")},
        "noise_units": NOISE_UNITS,
        "metrics": metrics,
        "training": {"time_s": {"data": t_data, "autoencoder": ae["time_s"],
                                "forecast": fc["time_s"], "noise_and_metrics": t_q},
                     "epochs": {"autoencoder": ae["epochs"], "forecast": fc["epochs"]},
                     "best_val": {"autoencoder": ae["best_val"], "forecast": fc["best_val"]},
                     "early_stopped": {"autoencoder": ae["early_stopped"],
                                       "forecast": fc["early_stopped"]},
                     "history": {"autoencoder": ae["history"], "forecast": fc["history"]},
                     "hardware": hw, "torch": torch.__version__, "threads": torch.get_num_threads()},
    }
