"""Issue 24's decoder screening: validation curves against wall time and the screening table.

    python -m bench.decoder_screening FIGURE.png [NAME=]MODEL ... [--log NAME=LOG.jsonl ...]

Each MODEL is a model folder trained with a short ``--config`` JSON (its card's validation
metrics and ``log.jsonl``); ``--log`` adds a curve from a training log alone (e.g. the shipped
v2 model's, the same configuration at full budget). Prints a markdown table: ε, worst Cp sensor,
C_L, C_D, α, α̇ (validation split), autoencoder wall time, decode time for 200 members (1 thread).

    python -m bench.decoder_screening --pod-floor DATA [--modes 400]

prints the POD projection error alone (validation split, basis of the train split) against the
number of modes: the floor of the POD family.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch


def curve(log: Path) -> tuple[list[float], list[float], list[float]]:
    """(wall minutes, validation loss, √(validation vorticity MSE)) per autoencoder epoch."""
    t, v, w = [], [], []
    for line in Path(log).read_text().splitlines():
        r = json.loads(line)
        if r.get("stage") == "autoencoder" and "epoch" in r and "val" in r:
            t.append(r["time_s"] / 60)
            v.append(r["val"])
            w.append(float(np.sqrt(r["val_terms"]["vorticity"])))
    return t, v, w


def decode_time(folder: Path, members: int = 200, repeats: int = 5) -> float:
    from estimator_fmu.artifact import load_model

    m = load_model(folder)
    xi = torch.randn(members, m.n, generator=torch.Generator().manual_seed(0))
    best = float("inf")
    with torch.no_grad():
        m.decoder(xi)
        for _ in range(repeats):
            t = time.perf_counter()
            m.decoder(xi)
            best = min(best, time.perf_counter() - t)
    return best


def table(models: dict[str, Path]) -> str:
    rows = ["| choice | ε | Cp worst sensor | C_L | C_D | α | α̇ | AE epochs | AE wall | decode 200 |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for name, f in models.items():
        card = json.loads((f / "card.json").read_text())
        m, t = card["metrics"]["validation"], card["training"]
        worst = int(np.argmax(m["cp_rmse_fraction_of_range"]))
        rows.append(
            f"| {name} | {m['epsilon_mean']:.3f} | "
            f"{100 * m['cp_rmse_fraction_of_range'][worst]:.2f} % (sensor {worst + 1}) | "
            f"{100 * m['cl_rmse_fraction_of_range']:.2f} % | {100 * m['cd_rmse_fraction_of_range']:.2f} % | "
            f"{m['alpha_rmse_deg']:.2f}° | {m['alpha_dot_rmse']:.3f} | {t['epochs']['autoencoder']} | "
            f"{t['time_s']['autoencoder'] / 60:.1f} min | {1e3 * decode_time(f):.1f} ms |")
    return "\n".join(rows)


def figure(path: Path, curves: dict[str, Path]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, log in curves.items():
        t, v, w = curve(log)
        axes[0].semilogy(t, v, label=name)
        axes[1].plot(t, w, label=name)
    axes[0].set_ylabel("validation loss (all terms)")
    axes[1].set_ylabel("√ validation vorticity MSE (normalised)")
    for ax in axes:
        ax.set_xlabel("autoencoder wall time [min], 2 shared cores")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def pod_floor(data: str, n_modes: int, ks: list[int]) -> dict[int, float]:
    from training.train.data import prepare
    from training.train.pod import pod_basis, projection_error

    prep = prepare(data)
    t = time.perf_counter()
    basis = pod_basis([prep.tensors[c]["vorticity"] for c in prep.split["train"]], n_modes)
    t_b = time.perf_counter() - t
    val = [prep.tensors[c]["vorticity"] for c in prep.split["validation"]]
    eps = projection_error(basis, val, ks)
    tr = projection_error(basis, [prep.tensors[c]["vorticity"] for c in prep.split["train"][:15]], ks)
    print(f"basis of {n_modes} modes from {int(basis['n_snapshots'])} snapshots in {t_b:.0f} s "
          f"({torch.get_num_threads()} threads)")
    print("| modes | " + " | ".join(str(k) for k in ks) + " |")
    print("|---" * (len(ks) + 1) + "|")
    print("| ε validation | " + " | ".join(f"{eps[k]:.3f}" for k in ks) + " |")
    print("| ε train (15 cases) | " + " | ".join(f"{tr[k]:.3f}" for k in ks) + " |")
    return eps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("figure", nargs="?", type=Path)
    p.add_argument("models", nargs="*", help="model folders, each optionally NAME=FOLDER")
    p.add_argument("--log", action="append", default=[], help="NAME=LOG.jsonl: a curve from a log alone")
    p.add_argument("--pod-floor", metavar="DATA")
    p.add_argument("--modes", type=int, default=400)
    a = p.parse_args()
    if a.pod_floor:
        pod_floor(a.pod_floor, a.modes, [k for k in (1, 5, 10, 20, 50, 100, 150, 200, 300, 400) if k <= a.modes])
        return
    torch.set_num_threads(1)
    named = {}
    for spec in a.models:
        name, _, folder = spec.rpartition("=")
        folder = Path(folder)
        named[name or json.loads((folder / "card.json").read_text())["config"]["name"]] = folder
    curves = {name: f / "log.jsonl" for name, f in named.items()}
    for spec in a.log:
        name, _, log = spec.partition("=")
        curves[name] = Path(log)
    figure(a.figure, curves)
    print(table(named))


if __name__ == "__main__":
    main()
