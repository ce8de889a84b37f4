"""``latentgust train report MODEL``: the card's metrics as a table against the goals, and a
figure (per-case ε, Cp RMSE per sensor, training curves)."""

from __future__ import annotations

from pathlib import Path

from .metrics import GOALS, goals


def format_report(card: dict, split: str = "test") -> str:
    m = card["metrics"][split]
    t = card["training"]
    lines = [f"model {card['name']} (config {card['config']['name']}, latent n = "
             f"{card['architecture']['latent_dim']}), dataset {card['dataset'].get('preset')} "
             f"({card['dataset']['n_cases']} cases), {split} split: {m['n_cases']} cases",
             "training time: " + ", ".join(f"{k} {v:.0f} s" for k, v in t["time_s"].items())
             + f"; epochs {t['epochs']}; {t['hardware'].get('device')}, {t['threads']} threads",
             "", f"{'metric':<44}{'value':>12}{'goal':>14}  ok"]

    def row(name, value, goal, ok):
        lines.append(f"{name:<44}{value:>12.4g}{goal:>14}  {'yes' if ok else 'NO'}")

    g = list(goals(m).values())  # today's goals (metrics.GOALS), also for an older card
    lcd = GOALS["cl_cd_rmse_fraction_of_range"]
    row("vorticity ε mean", m["epsilon_mean"], f"≤ {GOALS['epsilon_mean']}", g[0])
    worst = max(m["cp_rmse_fraction_of_range"])
    row("Cp RMSE / range, worst sensor", worst, f"≤ {GOALS['cp_rmse_fraction_of_range']}", g[1])
    row("C_L RMSE / range", m["cl_rmse_fraction_of_range"], f"≤ {lcd}", g[2])
    row("C_D RMSE / range", m["cd_rmse_fraction_of_range"], f"≤ {lcd}", g[3])
    row("α RMSE [deg]", m["alpha_rmse_deg"], f"≤ {GOALS['alpha_rmse_deg']:g}", g[4])
    lines.append(f"{'α̇ RMSE':<44}{m['alpha_dot_rmse']:>12.4g}")
    lines.append(f"{'forecast one-step latent RMSE':<44}{m['forecast_one_step_rmse']:>12.4g}")
    row("rollout final latent error, worst case", m["rollout_final_error_max"],
        f"< {m['latent_std_norm']:.3g}", g[5])
    lines += ["", "per case ε: " + ", ".join(f"{k} {v:.3f}" for k, v in m["epsilon_per_case"].items()),
              "Cp RMSE per sensor: " + ", ".join(f"{v:.3g}" for v in m["cp_rmse"])]
    return "\n".join(lines)


def plot_curves(card: dict, path: str | Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for ax, st in zip(axes, ("autoencoder", "forecast"), strict=True):
        h = card["training"]["history"][st]
        ax.semilogy([r["epoch"] for r in h], [r["train"] for r in h], label="train")
        ax.semilogy([r["epoch"] for r in h], [r["val"] for r in h], label="validation")
        ax.set_title(f"{st} loss")
        ax.set_xlabel("epoch")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_report(card: dict, path: str | Path, split: str = "test") -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = card["metrics"][split]
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    ids = list(m["epsilon_per_case"])
    axes[0].bar(range(len(ids)), [m["epsilon_per_case"][c] for c in ids])
    axes[0].axhline(GOALS["epsilon_mean"], color="k", ls="--", label="goal (mean)")
    axes[0].set_xticks(range(len(ids)), ids, rotation=90, fontsize=7)
    axes[0].set_title(f"vorticity ε per {split} case (mean {m['epsilon_mean']:.3f})")
    axes[0].legend()
    axes[1].bar(range(1, len(m["cp_rmse"]) + 1), [100 * v for v in m["cp_rmse_fraction_of_range"]])
    axes[1].axhline(3.0, color="k", ls="--", label="goal 3 %")
    axes[1].set_xlabel("sensor")
    axes[1].set_title("Cp RMSE, % of the sensor's range")
    axes[1].legend()
    for st, ls in (("autoencoder", "-"), ("forecast", "--")):
        h = card["training"]["history"][st]
        axes[2].semilogy([r["epoch"] for r in h], [r["val"] for r in h], ls, label=f"{st} val")
        axes[2].semilogy([r["epoch"] for r in h], [r["train"] for r in h], ls, alpha=0.5,
                         label=f"{st} train")
    axes[2].set_xlabel("epoch")
    axes[2].set_title("training curves")
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def report(model: str | Path, figure: str | Path | None = None, split: str = "test") -> str:
    from estimator_fmu.artifact import load_model

    card = load_model(model).card
    fig = Path(figure) if figure else Path(model) / f"report_{split}.png"
    plot_report(card, fig, split)
    return format_report(card, split) + f"\nfigure → {fig}"
