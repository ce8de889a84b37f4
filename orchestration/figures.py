"""Paper-style figure of a co-simulated run and its NetCDF summary (both written atomically)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from solver_fmu.files import atomic_path

from .master import HEALTH_COUNTS, LOADS, CosimResult, errors

LABELS = {"C_L": "$C_L$", "C_D": "$C_D$", "alpha": r"$\alpha$ (deg)", "alpha_dot": r"$\dot\alpha$ (rad $U_\infty/c$)"}


def _atomic(path: Path, write) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        write(tmp)
    return path


def plot_band(ax, res, q: str, band: str = "mean ± 2σ", mean: str = "estimate") -> None:
    """Truth, estimated mean and its ±2σ band of load/kinematic ``q`` (α in degrees) on ``ax``."""
    s = math.degrees(1) if q == "alpha" else 1.0
    m, sd = res.estimate[f"{q}_mean"] * s, res.estimate[f"{q}_std"] * s
    ax.fill_between(res.t, m - 2 * sd, m + 2 * sd, color="C1", alpha=0.3, label=band)
    ax.plot(res.t, res.truth[q] * s, "k", lw=1.2, label="truth")
    ax.plot(res.t, m, "C1--", lw=1.2, label=mean)
    ax.set_ylabel(LABELS[q])


def plot_run(res: CosimResult, path: str | Path, decoded_truth: np.ndarray | None = None) -> Path:
    """Truth vs mean ± 2σ for C_L, C_D, α, α̇; vorticity snapshots: true, (true-decoded,) estimated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_snap = min(3, len(res.fields_t))
    rows = 2 + (1 if decoded_truth is not None else 0) if n_snap else 0
    fig = plt.figure(figsize=(12, 4 + 2.2 * rows))
    gs = fig.add_gridspec(2 + rows, max(n_snap, 2) * 2)
    for i, q in enumerate(LOADS):
        ax = fig.add_subplot(gs[i // 2, (i % 2) * max(n_snap, 2):(i % 2 + 1) * max(n_snap, 2)])
        plot_band(ax, res, q)
        ax.set_xlabel("t (c/U∞)")
        if i == 0:
            ax.legend(fontsize=8)
    if n_snap:
        idx = np.linspace(0, len(res.fields_t) - 1, n_snap).round().astype(int)
        c = res.crop
        lim = float(np.nanpercentile(np.abs(res.true_fields), 99)) or 1.0
        series = [("true", res.true_fields)]
        if decoded_truth is not None:
            series.append(("true, decoded", decoded_truth))
        series.append(("estimated mean", res.est_fields))
        for r, (label, arr) in enumerate(series):
            for j, k in enumerate(idx):
                ax = fig.add_subplot(gs[2 + r, 2 * j:2 * j + 2])
                ax.imshow(arr[k], origin="lower", extent=(c[0], c[1], c[2], c[3]), cmap="RdBu_r", vmin=-lim, vmax=lim)
                ax.set_title(f"{label}, t = {res.fields_t[k]:.2f}", fontsize=9)
                ax.set_xticks([])
                ax.set_yticks([])
    e = errors(res)
    fig.suptitle(f"{res.case.name}: C_L RMSE {e['rmse_C_L']:.3f} ({100 * e['rmse_C_L_rel_range']:.1f} % of range), "
                 f"α RMSE {e['rmse_alpha_deg']:.2f}°, ε = {e['epsilon']:.3f}", fontsize=10)
    fig.tight_layout()
    try:
        return _atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    finally:
        plt.close(fig)


def encoded_truth(res: CosimResult, model):
    """The true snapshots encoded by ``model`` (a loaded artifact), ξ = E(ω_true, α̃, α̃̇), a
    float32 tensor (S, n); the kinematics are the truth's at the snapshot times."""
    idx = [int(np.argmin(np.abs(res.t - t))) for t in res.fields_t]
    return model.encode_truth(res.true_fields, res.truth["alpha"][idx], res.truth["alpha_dot"][idx])


def decoded_truth(res: CosimResult, model_path: str | Path) -> np.ndarray:
    """The true snapshots encoded and decoded by the model (offline, outside the FMUs: the
    paper's "true-decoded" row): ω̂ = D(E(ω_true, α̃, α̃̇)), physical units, (S, ny, nx)."""
    import torch

    from estimator_fmu.artifact import load_model

    model = load_model(model_path)
    with torch.no_grad():
        w = model.decoder(encoded_truth(res, model))[:, 0].numpy()
    return np.asarray(model.denormalise("vorticity", w), np.float32)


def mean_field_decoder(model_path: str | Path):
    """ξ̄ (n,) → the decoded vorticity, physical (ny, nx) float32: the Python estimator's own field
    (decoder at the ensemble mean), for :func:`orchestration.master.run`'s ``decode`` with a unit
    that writes no field (the native one). The model loads at the first call: a run whose unit writes
    its own field never loads it."""
    import functools

    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import decoded_vorticity

    model = functools.cache(lambda: load_model(model_path))
    return lambda xi: decoded_vorticity(model(), np.asarray(xi)[:model().n])  # the FMU's outputs: 0 beyond n


def to_dataset(res: CosimResult):
    import json
    from dataclasses import asdict

    import xarray as xr

    from solver_fmu.schema import UNITS

    data = {f"true_{q}": ("t", res.truth[q]) for q in LOADS}
    data.update({f"{q}_{s}": ("t", res.estimate[f"{q}_{s}"]) for q in LOADS for s in ("mean", "std")})
    data.update(true_Cp=(("t", "sensor"), res.truth["Cp"]), reading_Cp=(("t", "sensor"), res.readings),
                Cp_mean=(("t", "sensor"), res.estimate["Cp_mean"]), Cp_std=(("t", "sensor"), res.estimate["Cp_std"]),
                innovation_rms=("t", res.estimate["innovation_rms"]), spread=("t", res.estimate["spread"]))
    coords = {"t": res.t, "sensor": np.arange(1, 12)}
    for h in HEALTH_COUNTS:  # health (issue 25: dropped readings, collapse, moves to the catalogue)
        if h in res.estimate:
            data[h] = ("t", np.asarray(res.estimate[h], np.int32))
    if res.slice_truth is not None and len(res.slice_x):
        data.update(true_slice_vorticity=(("t", "slice_x", "slice_y"), res.slice_truth),
                    reading_slice_vorticity=(("t", "slice_x", "slice_y"), res.slice_readings))
        coords.update(slice_x=np.asarray(res.slice_x, float),
                      slice_y=np.asarray(res.card.crop_y, float))
    ds = xr.Dataset(data, coords=coords)
    for v in ds.data_vars:
        ds[v].attrs["units"] = ("rad" if "alpha" in v and "dot" not in v else "rad U_inf/c" if "alpha_dot" in v
                                else UNITS["vorticity"] if "slice_vorticity" in v else "1")
    ds["t"].attrs["units"] = "c/U_inf"
    ds.attrs.update({"title": "LatentGust co-simulation summary", "case": json.dumps(asdict(res.case)),
                     "card_digest": res.card_digest, "errors": json.dumps(errors(res)),
                     "timings": json.dumps(res.timings), "health": json.dumps(health(res))})
    return ds


def health(res: CosimResult) -> dict:
    """Run-level health: readings dropped (gate, stuck), cycles with a collapsed ensemble, moves to the
    training catalogue (the estimator's cumulative ``recoveries``)."""
    e = res.estimate
    rej = np.asarray(e.get("n_rejected", [0]), int)
    col = np.asarray(e.get("ensemble_status", [0]), int)
    rec = np.asarray(e.get("recoveries", [0]), int)
    return {"readings_rejected": int(rej.sum()), "cycles_with_rejections": int(np.count_nonzero(rej)),
            "recoveries": int(rec.max(initial=0)),
            "cycles_collapsed": int(np.count_nonzero(col == 1)),
            "first_collapsed_t": float(res.t[np.argmax(col == 1)]) if np.any(col == 1) else None}


def report_health(res: CosimResult, prog: str) -> int:
    """Print the calibration and the health of a finished run; the exit status: 3 when the
    ensemble collapsed in some cycle (its estimate cannot be trusted there), else 0."""
    e = errors(res)
    print("calibration (cycles 1…K | gust window): " + "; ".join(
        f"{q} ±1σ {100 * e[f'cal_{q}']['coverage_1sigma']:.0f} % ±2σ {100 * e[f'cal_{q}']['coverage_2sigma']:.0f} % "
        f"spread/skill {e[f'cal_{q}']['spread_skill']:.2f} CRPS {e[f'cal_{q}']['crps']:.3g} | "
        f"±2σ {100 * e[f'cal_gust_{q}']['coverage_2sigma']:.0f} %" for q in LOADS))
    h = health(res)
    print(f"health: {h['readings_rejected']} reading(s) dropped in {h['cycles_with_rejections']} cycle(s); "
          f"{h['cycles_collapsed']} cycle(s) with a collapsed ensemble; {h['recoveries']} move(s) to the training "
          f"catalogue")
    if h["cycles_collapsed"]:
        print(f"{prog}: error: the ensemble collapsed (first at t = {h['first_collapsed_t']:.3f}): the estimate "
              "and its error bars are not trustworthy from there on", file=sys.stderr)
        return 3
    return 0


def save_summary(res: CosimResult, path: str | Path) -> Path:
    ds = to_dataset(res)
    return _atomic(path, lambda p: ds.to_netcdf(p, engine="h5netcdf"))
