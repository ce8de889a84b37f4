"""The native estimator FMU's variables: the one table its model description and its C value
references (``lgn_vars.h``) are both generated from (``estimator_fmu.native.codegen``).

Names, units and meanings follow the Python FMU (``estimator_fmu/fmu/latentgust_estimator.py``)
for the scalar outputs it shares; ``gramian_rank`` is new. Value references are grouped by kind.
"""

from __future__ import annotations

from dataclasses import dataclass

N_SENSORS = 11
N_LATENT_MAX = 16
LOADS = (("C_L", "1", "lift coefficient"), ("C_D", "1", "drag coefficient"),
         ("alpha", "rad", "angle of attack"), ("alpha_dot", "rad U_inf/c", "pitch rate"))


@dataclass(frozen=True)
class Var:
    name: str
    vr: int
    type: str  # Real | Integer | Boolean | String
    causality: str  # parameter | calculatedParameter | input | output
    macro: str  # C name of the value reference
    description: str
    start: str | None = None
    unit: str | None = None

    @property
    def variability(self) -> str:
        if self.causality in ("parameter", "calculatedParameter"):
            return "fixed"
        return "discrete" if self.causality == "output" else "continuous" if self.type == "Real" else "discrete"

    @property
    def initial(self) -> str | None:
        return {"parameter": "exact", "calculatedParameter": "calculated", "output": "exact"}.get(self.causality)


def variables() -> list[Var]:
    v: list[Var] = []
    par = "parameter"
    v += [Var("ensemble_size", 1, "Integer", par, "VR_ENSEMBLE_SIZE", "ensemble size M", "200"),
          Var("seed", 2, "Integer", par, "VR_SEED", "seed of the filter's Philox4x32-10 streams (initial ensemble, "
              "process noise, perturbations)", "0"),
          Var("variant", 1, "String", par, "VR_VARIANT", "analysis: 'auto' (sEnKF if d <= M else ES-EnKF), 'senkf' "
              "or 'es'", "auto"),
          Var("model_error", 1, "Boolean", par, "VR_MODEL_ERROR", "add the card's per-sensor representation error "
              "of the pressure head to noise_variance_cp", "true"),
          Var("noise_variance_cp", 1, "Real", par, "VR_NOISE_VARIANCE_CP", "observation-noise variance of each Cp "
              "sensor, in the model's normalised Cp units", "0.0001", "1"),
          Var("process_noise_variance", 2, "Real", par, "VR_PROCESS_NOISE_VARIANCE", "process noise Q = value * I "
              "per forecast step (normalised latent units); 0: the card's Q", "0", "1"),
          Var("inflation", 3, "Real", par, "VR_INFLATION", "multiplicative inflation of the analysis anomalies",
              "1", "1"),
          Var("initial_bias", 4, "Real", par, "VR_INITIAL_BIAS", "bias added to every component of the initial "
              "latent mean (normalised units)", "0.01", "1"),
          Var("initial_variance", 5, "Real", par, "VR_INITIAL_VARIANCE", "variance of the initial ensemble about its "
              "mean (normalised units)", "0.0001", "1")]
    calc = "calculatedParameter"
    v += [Var("model_dt", 10, "Real", calc, "VR_MODEL_DT", "the model's forecast step: the communication step to use",
              unit="c/U_inf"),
          Var("latent_dim", 10, "Integer", calc, "VR_LATENT_DIM", "latent dimension n of the model"),
          Var("n_slices", 11, "Integer", calc, "VR_N_SLICES", "number of vorticity slices assimilated (always 0: "
              "pressure only)"),
          Var("card_digest", 10, "String", calc, "VR_CARD_DIGEST", "sha256 (16 hex digits) of the model card"),
          Var("card_summary", 11, "String", calc, "VR_CARD_SUMMARY", "JSON: the card's grid, sensors and model dt "
              "(estimator_fmu.fmu.session.card_summary)")]
    for i in range(N_SENSORS):
        v.append(Var(f"Cp[{i + 1}]", 100 + i, "Real", "input", f"VR_CP_IN_{i}", f"measured pressure coefficient at "
                     f"sensor {i + 1}; NaN: missing in this cycle", "NaN", "1"))
    for q, (name, unit, desc) in enumerate(LOADS):
        v.append(Var(f"{name}_mean", 20 + 2 * q, "Real", "output", f"VR_LOAD_MEAN_{q}", f"estimated {desc}: ensemble "
                     "mean", "0", unit))
        v.append(Var(f"{name}_std", 21 + 2 * q, "Real", "output", f"VR_LOAD_STD_{q}", f"estimated {desc}: ensemble "
                     "standard deviation", "0", unit))
    for i in range(N_SENSORS):
        v.append(Var(f"Cp_mean[{i + 1}]", 200 + i, "Real", "output", f"VR_CP_MEAN_{i}", f"estimated Cp at sensor "
                     f"{i + 1}: mean", "0", "1"))
        v.append(Var(f"Cp_std[{i + 1}]", 300 + i, "Real", "output", f"VR_CP_STD_{i}", f"estimated Cp at sensor "
                     f"{i + 1}: std", "0", "1"))
    for i in range(N_LATENT_MAX):
        v.append(Var(f"xi_mean[{i + 1}]", 400 + i, "Real", "output", f"VR_XI_MEAN_{i}", f"latent state component "
                     f"{i + 1} (normalised; 0 beyond latent_dim)", "0", "1"))
        v.append(Var(f"xi_std[{i + 1}]", 500 + i, "Real", "output", f"VR_XI_STD_{i}", f"latent state component "
                     f"{i + 1}: std", "0", "1"))
    v += [Var("innovation_rms", 30, "Real", "output", "VR_INNOVATION_RMS", "health: RMS of the whitened innovation "
              "over the assimilated sensors (NaN if none)", "0", "1"),
          Var("spread", 31, "Real", "output", "VR_SPREAD", "health: RMS ensemble standard deviation of the latent "
              "state", "0", "1"),
          Var("n_assimilated", 30, "Integer", "output", "VR_N_ASSIMILATED", "health: Cp sensors assimilated in the "
              "last cycle", "0"),
          Var("cycle", 31, "Integer", "output", "VR_CYCLE", "forecast-analysis cycles done", "0"),
          Var("gramian_rank", 32, "Integer", "output", "VR_GRAMIAN_RANK", "rank at 99 % energy of the one-step "
              "observability Gramian through the sensors used this cycle (pressure head's Jacobian at the forecast "
              "ensemble; 0 when none)", "0")]
    return v
