"""The native estimator FMU's variables: the rows of the estimator's signal table
(:data:`latentgust_contract.signals.ESTIMATOR`: type, causality, unit, description, default) that
the C unit implements, plus its own ``gramian_rank``; each with a value reference. Its model
description and its C value references, parameter start values and string choices (``lgn_vars.h``)
are all generated from :func:`variables` (``estimator_fmu.native.codegen``): nothing of the table
is re-typed in C. Pressure only: no slices, PIV, vorticity files or model path
(the model is compiled in). ``Cp[i]`` start as NaN (missing) here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from latentgust_contract.signals import ESTIMATOR_BY_NAME

#: signal-table rows the native unit implements → (first value reference, C macro stem)
ROWS = {"ensemble_size": (1, "ENSEMBLE_SIZE"), "seed": (2, "SEED"), "variant": (1, "VARIANT"),
        "model_error": (1, "MODEL_ERROR"), "center_perturbations": (2, "CENTER_PERTURBATIONS"),
        "noise_variance_cp": (1, "NOISE_VARIANCE_CP"), "process_noise_variance": (2, "PROCESS_NOISE_VARIANCE"),
        "inflation": (3, "INFLATION"), "initial_bias": (4, "INITIAL_BIAS"), "initial_variance": (5, "INITIAL_VARIANCE"),
        "innovation_gate": (6, "INNOVATION_GATE"), "collapse_fraction": (7, "COLLAPSE_FRACTION"),
        "inflation_variance": (8, "INFLATION_VARIANCE"), "stuck_cycles": (3, "STUCK_CYCLES"),
        "predictive_error": (3, "PREDICTIVE_ERROR"), "adaptive_inflation": (2, "ADAPTIVE_INFLATION"),
        "model_dt": (10, "MODEL_DT"), "latent_dim": (10, "LATENT_DIM"), "n_slices": (11, "N_SLICES"),
        "card_digest": (10, "CARD_DIGEST"), "card_summary": (11, "CARD_SUMMARY"),
        "Cp": (100, "CP_IN"),
        "C_L_mean": (20, "LOAD_MEAN_0"), "C_L_std": (21, "LOAD_STD_0"), "C_D_mean": (22, "LOAD_MEAN_1"),
        "C_D_std": (23, "LOAD_STD_1"), "alpha_mean": (24, "LOAD_MEAN_2"), "alpha_std": (25, "LOAD_STD_2"),
        "alpha_dot_mean": (26, "LOAD_MEAN_3"), "alpha_dot_std": (27, "LOAD_STD_3"),
        "Cp_mean": (200, "CP_MEAN"), "Cp_std": (300, "CP_STD"), "xi_mean": (400, "XI_MEAN"), "xi_std": (500, "XI_STD"),
        "innovation_rms": (30, "INNOVATION_RMS"), "spread": (31, "SPREAD"), "n_assimilated": (30, "N_ASSIMILATED"),
        "cycle": (31, "CYCLE"), "n_rejected": (33, "N_REJECTED"), "rejected_total": (34, "REJECTED_TOTAL"),
        "ensemble_status": (35, "ENSEMBLE_STATUS"), "prior_inflation": (32, "PRIOR_INFLATION"),
        "recovery_ratio": (9, "RECOVERY_RATIO"), "recoveries": (36, "RECOVERIES")}


@dataclass(frozen=True)
class Var:
    name: str
    vr: int
    type: str  # Real | Integer | Boolean | String
    causality: str  # parameter | calculatedParameter | input | output
    variability: str
    macro: str  # C name of the value reference
    description: str
    start: str | None = None
    unit: str | None = None
    choices: tuple[str, ...] | None = None  # String parameters: the allowed values (the table's)

    @property
    def initial(self) -> str | None:
        return {"parameter": "exact", "calculatedParameter": "calculated", "output": "exact"}.get(self.causality)


def _start(value, type_: str) -> str | None:
    if value is None:
        return None
    if type_ == "Boolean":
        return "true" if value else "false"
    if type_ == "Real":
        v = float(value)
        return "NaN" if math.isnan(v) else repr(v)
    return str(value)


def variables() -> list[Var]:
    out = []
    for name, (vr, stem) in ROWS.items():
        s = ESTIMATOR_BY_NAME[name]
        default = s.default
        if name == "Cp":
            default = math.nan  # missing until the host sets it
        if s.causality == "output" and default is None:
            default = 0
        for i, full in enumerate(s.names):
            macro = f"VR_{stem}" if not s.dims else f"VR_{stem}_{i}"
            desc = s.element_description((i + 1,) if s.dims else ())
            if name == "n_slices":
                desc = "number of vorticity slices assimilated (0: the native estimator is pressure only)"
            out.append(Var(full, vr + i, s.type, s.causality, s.variability, macro, desc,
                           None if s.causality == "calculatedParameter" else _start(default, s.type),
                           s.unit if s.type == "Real" else None, s.choices))
    out.append(Var("gramian_rank", 32, "Integer", "output", "discrete", "VR_GRAMIAN_RANK", "rank at 99 % energy of "
                   "the one-step observability Gramian through the sensors used this cycle (the pressure head's "
                   "Jacobian at the forecast ensemble; 0 when none)", "0"))
    return out
