"""Figure of one case in the layout of the paper's Fig. 4: kinematics, loads, Cp at sensor 5 and
vorticity snapshots (inertial frame, airfoil outline drawn at its instantaneous angle)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .bodies import make_body
from .motion import rotation
from .solver import SimulationResult


def plot_result(result: SimulationResult, path: str | Path, n_snapshots: int = 4, sensor: int = 5) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = result.t
    fig = plt.figure(figsize=(13, 8.5), constrained_layout=True)
    top = fig.add_gridspec(2, 1, height_ratios=[1.0, 1.1])
    row1 = top[0].subgridspec(1, 3)
    ax = fig.add_subplot(row1[0])
    ax.plot(t, np.degrees(result.alpha), "k-", label="α [deg]")
    ax2 = ax.twinx()
    ax2.plot(t, result.alpha_dot, "C3--", label="α̇")
    ax.set_xlabel("t U∞/c")
    ax.set_ylabel("α [deg]")
    ax2.set_ylabel("α̇ [rad U∞/c]", color="C3")
    ax.set_title("kinematics")
    ax = fig.add_subplot(row1[1])
    ax.plot(t, result.cl, label="C_L")
    ax.plot(t, result.cd, label="C_D")
    ax.set_xlabel("t U∞/c")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title("loads")
    ax = fig.add_subplot(row1[2])
    if result.cp.shape[1] >= sensor:
        ax.plot(t, result.cp[:, sensor - 1], "C2")
        ax.set_title(f"C_p at sensor {sensor}")
    ax.set_xlabel("t U∞/c")
    ax.grid(alpha=0.3)
    row2 = top[1].subgridspec(1, n_snapshots)
    idx = np.linspace(0, len(t) - 1, n_snapshots + 1)[1:].astype(int)
    vmax = max(float(np.percentile(np.abs(result.vorticity[idx]), 99.5)), 1e-9)
    body = make_body(result.config.body, result.config.dx) if result.config.body is not None else None
    pivot = np.asarray(result.config.motion.pivot)
    for k, i in enumerate(idx):
        ax = fig.add_subplot(row2[k])
        ax.imshow(result.vorticity[i], origin="lower", cmap="RdBu_r", vmin=-vmax, vmax=vmax,
                  extent=(result.crop_x[0], result.crop_x[-1], result.crop_y[0], result.crop_y[-1]))
        if body is not None:
            outline = (body._arc - pivot) @ rotation(-result.alpha[i]).T + pivot
            ax.fill(outline[:, 0], outline[:, 1], color="0.3")
        ax.set_title(f"ω, t = {t[i]:.2f}")
        ax.set_aspect("equal")
        ax.set_xlabel("x/c")
    fig.suptitle("LatentGust flow case")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
