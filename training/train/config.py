"""Frozen, self-validating training configurations: ``paper``, ``cpu`` (default), ``tiny``,
``fixed-alpha``; or a JSON file with the same fields (``TrainConfig.from_file``).

The architecture's ``field_shape`` and ``n_sensors`` are placeholders here: the trainer sets
them from the dataset (the paper's 120 × 240 at Δx = 0.02), so one config trains on any grid.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from estimator_fmu.errors import ConfigError
from estimator_fmu.networks import PAPER_ARCHITECTURE, check_architecture

from .errors import TrainConfigError

AE_WEIGHTS = {"vorticity": 1.0, "cp": 1.0, "cl": 1.0, "cd": 1.0, "alpha": 1.0, "alpha_dot": 1.0,
              "observability": 1.0, "temporal": 500.0}  # MISSION §2: all β = 1, β_t = 500
FC_WEIGHTS = {"rollout": 1.0, "one_step": 100.0, "equilibrium": 100.0}


@dataclass(frozen=True)
class TrainConfig:
    name: str
    architecture: dict = field(default_factory=lambda: copy.deepcopy(PAPER_ARCHITECTURE))
    seed: int = 0  # network init and batch order
    split_seed: int = 0  # division of the dataset's test ids into validation / test
    # autoencoder
    ae_epochs: int = 1000
    ae_lr: float = 1e-3
    ae_patience: int = 50
    ae_weights: dict = field(default_factory=lambda: dict(AE_WEIGHTS))
    ae_window: int | None = None  # snapshots per window (None: one batch = one whole case, v2)
    ae_batch_windows: int = 1  # windows per optimizer step (with ae_window)
    ae_schedule: str = "constant"  # learning rate over the stage: constant | cosine
    ae_warmup: float = 0.0  # cosine: fraction of the stage's steps with a linear warm-up
    ae_lr_floor: float = 0.0  # cosine: final learning rate as a fraction of ae_lr
    # regularisation (the decoder study: the autoencoder overfits 70 training cases)
    ae_weight_decay: float = 0.0  # > 0: AdamW with this decoupled weight decay (0: Adam, v2)
    ae_latent_noise: float = 0.0  # std of Gaussian noise on ξ before the decoder and heads (latent units)
    ae_input_noise: float = 0.0  # std of Gaussian noise on the encoder's input (normalised field / POD coefficients)
    # forecast
    fc_epochs: int = 2000
    fc_lr: float = 1e-3
    fc_patience: int = 200
    fc_cases_per_batch: int = 8
    fc_window: int | None = None  # snapshots per training window (None: start → end of case)
    fc_start_offset: int = 3  # snapshots after the latent path leaves the undisturbed one
    fc_departure_tol: float = 0.05  # departure: ‖ξ − ξ_und‖ > tol · its maximum over the case
    fc_weights: dict = field(default_factory=lambda: dict(FC_WEIGHTS))
    integrator: str = "rk4"
    # running
    checkpoint_interval_s: float = 300.0
    device: str = "auto"  # auto | cpu | cuda
    threads: int | None = None  # torch threads of the autoencoder stage (None: all cores)
    fc_threads: int = 1  # forecast stage: tiny sequential ops, where extra threads only cost
    max_train_cases: int | None = None  # limit (measurements); None = the whole train split
    reductions: tuple[str, ...] = ()  # what this config gives up against Table A.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "reductions", tuple(self.reductions))
        try:
            check_architecture(self.architecture)
        except ConfigError as err:
            raise TrainConfigError("architecture", self.architecture, str(err)) from err
        for f in ("ae_epochs", "fc_epochs", "ae_patience", "fc_patience", "fc_cases_per_batch"):
            v = getattr(self, f)
            if not (isinstance(v, int) and v >= 1):
                raise TrainConfigError(f, v, "an integer ≥ 1")
        for f in ("ae_lr", "fc_lr", "fc_departure_tol"):
            if not getattr(self, f) > 0:
                raise TrainConfigError(f, getattr(self, f), "> 0")
        if self.checkpoint_interval_s < 0:
            raise TrainConfigError("checkpoint_interval_s", self.checkpoint_interval_s, "≥ 0")
        if self.integrator not in ("rk4", "euler"):
            raise TrainConfigError("integrator", self.integrator, "'rk4' or 'euler'")
        if self.device not in ("auto", "cpu", "cuda"):
            raise TrainConfigError("device", self.device, "auto | cpu | cuda")
        if self.ae_window is not None and not (isinstance(self.ae_window, int) and self.ae_window >= 3):
            raise TrainConfigError("ae_window", self.ae_window, "None or an integer ≥ 3 (the temporal term)")
        if not (isinstance(self.ae_batch_windows, int) and self.ae_batch_windows >= 1):
            raise TrainConfigError("ae_batch_windows", self.ae_batch_windows, "an integer ≥ 1")
        if self.ae_schedule not in ("constant", "cosine"):
            raise TrainConfigError("ae_schedule", self.ae_schedule, "'constant' or 'cosine'")
        if not (0.0 <= self.ae_warmup < 1.0 and 0.0 <= self.ae_lr_floor <= 1.0):
            raise TrainConfigError("ae_warmup/ae_lr_floor", (self.ae_warmup, self.ae_lr_floor),
                                   "0 ≤ ae_warmup < 1 and 0 ≤ ae_lr_floor ≤ 1")
        for f in ("ae_weight_decay", "ae_latent_noise", "ae_input_noise"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise TrainConfigError(f, v, "a finite number ≥ 0")
        if self.fc_window is not None and self.fc_window < 3:
            raise TrainConfigError("fc_window", self.fc_window, "None or ≥ 3")
        if set(self.ae_weights) != set(AE_WEIGHTS):
            raise TrainConfigError("ae_weights", sorted(self.ae_weights), f"keys {sorted(AE_WEIGHTS)}")
        if set(self.fc_weights) != set(FC_WEIGHTS):
            raise TrainConfigError("fc_weights", sorted(self.fc_weights), f"keys {sorted(FC_WEIGHTS)}")

    # -- (de)serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["reductions"] = list(self.reductions)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        if not isinstance(d, dict):
            raise TrainConfigError("config", type(d).__name__, "a JSON object of TrainConfig fields")
        known = {f.name for f in dataclasses.fields(cls)}
        extra = set(d) - known
        if extra:
            raise TrainConfigError("keys", sorted(extra), f"only {sorted(known)}")
        required = [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        for k in required:
            if k not in d:
                raise TrainConfigError(k, "nothing", "a value (a required field of the JSON file)")
        return cls(**d)

    @classmethod
    def from_file(cls, path: str | Path) -> TrainConfig:
        try:
            with open(path, encoding="utf-8") as f:
                d = json.load(f)
        except (UnicodeDecodeError, json.JSONDecodeError) as err:
            raise TrainConfigError("config", str(path), f"a JSON file of TrainConfig fields ({err})") from None
        return cls.from_dict(d)

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def with_grid(self, field_shape: tuple[int, int], n_sensors: int) -> TrainConfig:
        arch = dict(self.architecture, field_shape=[int(field_shape[0]), int(field_shape[1])],
                    n_sensors=int(n_sensors))
        return self.replace(architecture=arch)

    def digest(self, ignore: tuple[str, ...] = ("checkpoint_interval_s", "threads", "fc_threads",
                                                "device")
               ) -> str:
        """Hash of everything that changes the trained weights."""
        d = {k: v for k, v in self.to_dict().items() if k not in ignore}
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _arch(**changes) -> dict:
    a = copy.deepcopy(PAPER_ARCHITECTURE)
    a.update(changes)
    return a


#: The cpu network (docs/training.md: 1.36 CPU-s per 250-snapshot case against ≈ 45 for
#: Table A.1, equal training loss at equal epochs in a short comparison).
CPU_NETWORK = _arch(first_stride=4, resample="shuffle", encoder_channels=[[16, 16], [16, 16], [4, 4]],
                    pooling=[2, 3], decoder_channels=[[4, 4], [16, 16], [16, 16]])
CPU_REDUCTIONS = (
    "input pixel-unshuffled by 4 (120 x 240 x 1 -> 30 x 60 x 16): no convolution at full resolution",
    "encoder conv stages [[16, 16], [16, 16], [4, 4]] at 30 x 60, 15 x 30, 5 x 10 with pooling "
    "[2, 3] (paper: [[32, 32], [16, 16], [8, 8], [4, 4]] at 120 x 240 ... 6 x 12, pooling [2, 2, 5])",
    "bottleneck 4 x 5 x 10 = 200 (paper 4 x 6 x 12 = 288)",
    "decoder mirror [[4, 4], [16, 16], [16, 16]], then a conv to 16 channels and pixel-shuffle by 4 to "
    "120 x 240 (paper: conv 32, 32 and conv 1 at full resolution)",
)

#: The POD-DL-ROM variant (issue 24): POD basis of 150 modes (17 MB of float32 at 120 × 240), MLPs
#: between its normalised coefficients and ξ; trains in coefficient space on one thread.
POD_NETWORK = _arch(**{**CPU_NETWORK, "family": "pod", "pod_modes": 150, "encoder_dense": [256, 256],
                       "decoder_dense": [256, 256]})
POD_REDUCTIONS = (
    "decoder: POD-DL-ROM (Fresca & Manzoni 2022) instead of Table A.1's convolutions: omega_n = mean + "
    "150 POD modes of the train split (mean-centred) with coefficients from an MLP 10 -> 256 -> 256 -> 150; "
    "encoder: projection on the same modes, then with the kinematics branch an MLP 150+64 -> 256 -> 256 -> 10",
    "150 modes: the 20 MB model budget (each mode is 115 kB of float32); the projection alone sets the "
    "floor of epsilon (docs/training.md)",
)

def _pod_config(name: str, ae_epochs: int, note: str) -> TrainConfig:
    """The POD variant: windows of 25 snapshots, 8 a step, a cosine schedule; ``ae_epochs`` of budget."""
    return TrainConfig(
        name=name,
        architecture=dict(POD_NETWORK),
        ae_epochs=ae_epochs, ae_patience=ae_epochs, ae_lr=2e-3, ae_window=25, ae_batch_windows=8,
        ae_schedule="cosine", ae_warmup=0.02, ae_lr_floor=0.01,
        fc_epochs=300, fc_patience=50, checkpoint_interval_s=300.0, threads=1,
        reductions=POD_REDUCTIONS + (
            f"autoencoder {ae_epochs} epochs of 97 steps (8 windows of 25 snapshots each), cosine learning rate "
            f"2e-3 -> 2e-5{note}; forecast 300 epochs (patience 50)",),
    )


CONFIGS: dict[str, TrainConfig] = {
    # Table A.1 exactly; meant for a GPU (≈ 27 min per epoch on 2 CPU cores).
    "paper": TrainConfig(name="paper"),
    # The default: chosen by measurement (docs/training.md) to train in ≤ 2 h on 2 cores.
    "cpu": TrainConfig(
        name="cpu",
        architecture=dict(CPU_NETWORK),
        ae_epochs=50, ae_patience=15, fc_epochs=300, fc_patience=50,
        checkpoint_interval_s=300.0,
        reductions=CPU_REDUCTIONS + (
            "autoencoder epochs 50 (patience 15), forecast epochs 300 (patience 50): the 2-hour "
            "budget on 2 cores (docs/training.md)",),
    ),
    # Issue 24: the POD variant with windows of 25 snapshots and a cosine schedule.
    "pod": _pod_config("pod", 400, ""),
    # The shipped model (models/latentgust-cpu-v3, `make train`): the pod config at full budget, ≈ 45 min on 2 cores.
    "cpu-v3": _pod_config("cpu-v3", 1000, ", best validation epoch kept"),
    # Unit tests: seconds on a small grid.
    "tiny": TrainConfig(
        name="tiny",
        architecture=_arch(latent_dim=4, first_stride=2, encoder_channels=[[4], [4], [2]],
                           pooling=[2, 2], kinematics_layers=[8], encoder_dense=[16],
                           decoder_dense=[16], decoder_channels=[[2], [4], [4]],
                           loads_layers=[16], f_inv_layers=[16], forecast_layers=[16, 16]),
        ae_epochs=6, ae_patience=100, fc_epochs=6, fc_patience=100, fc_cases_per_batch=2,
        checkpoint_interval_s=0.0, threads=1,
        reductions=("test model: latent 4, a few channels, 6 epochs per stage",),
    ),
    # Shadow-region study (paper §3.2): n = 7, no kinematics branch.
    "fixed-alpha": TrainConfig(
        name="fixed-alpha",
        architecture=_arch(**{**CPU_NETWORK, "latent_dim": 7, "kinematics": False}),
        ae_epochs=30, ae_patience=10, fc_epochs=300, fc_patience=50,
        reductions=CPU_REDUCTIONS + (
            "latent 7, no kinematics branch (paper §3.2)",
            "autoencoder epochs 30 (500-snapshot cases cost twice the cpu config's per epoch)"),
    ),
}


def get_config(name_or_file: str | TrainConfig) -> TrainConfig:
    if isinstance(name_or_file, TrainConfig):
        return name_or_file
    if name_or_file in CONFIGS:
        return CONFIGS[name_or_file]
    p = Path(name_or_file)
    if p.is_file():
        return TrainConfig.from_file(p)
    raise TrainConfigError("config", name_or_file, f"one of {sorted(CONFIGS)} or a JSON file")
