"""Experiment 4 — shadow region (paper §3.2): the fixed-α = 20° model, PIV vorticity outside the
shadow beneath the airfoil (d ≈ 2·10⁴, ES-EnKF), vorticity-only vs vorticity + pressure, on the
case D_y = −0.58, σ = 0.18, y₀ = −0.16, t₀ = 0.9 (``solver_fmu.cases.SHADOW``), initial ensemble
bias 0.5, variance 0.25, process-noise variance 1e−2.

Not runnable yet: it needs the fixed-α dataset and model (``make data-fixed``, ``make
train-fixed`` → ``models/latentgust-fixed-alpha-v1``) and a PIV observation in the estimator
FMU. Until then it stops with :class:`PrerequisiteMissingError` / :class:`ExperimentSkipped`
naming what to build."""

from __future__ import annotations

from .common import ExperimentSkipped, Output, PrerequisiteMissingError, Settings

NAME = "shadow"
#: the paper's filter settings of this study
INITIAL_BIAS, INITIAL_VARIANCE, PROCESS_NOISE = 0.5, 0.25, 1e-2
PIV_NOISE, PRESSURE_NOISE = 1e-1, 1e-4


def run(settings: Settings, out: Output, progress=print) -> dict:
    if not (settings.fixed_model / "card.json").is_file():
        raise PrerequisiteMissingError(
            f"the shadow study needs the fixed-α = 20° model at {settings.fixed_model}, which does not exist: build "
            "its dataset and model with `make data-fixed` (the fixed-alpha preset, 500 snapshots every 0.02) and "
            "`make train-fixed` (latent dimension 7), or pass --fixed-model PATH")
    raise ExperimentSkipped(
        f"the fixed-α model exists ({settings.fixed_model}), but the estimator FMU has no PIV (masked-vorticity) "
        "observation yet: the shadow study needs `estimator_fmu.observations.piv_mask` wired into the FMU and the "
        "master (issue 18, 'Cost of the large observation operators')")
