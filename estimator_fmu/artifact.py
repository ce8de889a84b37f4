"""Trained-model artifacts (``docs/artifact-contract``): a folder with ``card.json`` and
``weights.safetensors``.

    model = load_model("models/latentgust-cpu-v3")   # validated; torch modules in eval mode
    xi = model.encoder(omega_n, kin_n)                # (B, 1, ny, nx), (B, 2) → (B, n)
    omega_n = model.decoder(xi); loads_n = model.loads(xi); xi_next = model.forecast(xi)
    cp = model.denormalise("cp", loads_n[:, LOADS_OUTPUTS["cp"]])

:func:`save_model` writes a temporary folder beside the target and renames it into place, so a
model folder only ever exists complete. :func:`load_model` checks the card (schema version,
keys, internal consistency) and the weights (every tensor the card's architecture needs, with
its shape, float32, nothing else) and raises the named :mod:`~estimator_fmu.errors` classes.
Imports only numpy, torch and safetensors (no pickles anywhere).
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
import shutil
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from latentgust_contract.card import CARD_KEYS, NORMALISED, SCHEMA_VERSION, Card, check_keys
from latentgust_contract.errors import ContractError

from .errors import (
    ArtifactCorruptError,
    ArtifactMismatchError,
    ArtifactNotFoundError,
    ArtifactSchemaError,
    ConfigError,
)
from .networks import LOADS_OUTPUTS, NeuralODEStep, build_networks, check_architecture, pressure_head

CARD = "card.json"
WEIGHTS = "weights.safetensors"
NETS = ("encoder", "decoder", "loads", "f_inv", "forecast")


@dataclass
class TrainedModel:
    """A loaded (or freshly trained) model: torch modules (float32, eval mode) plus the card."""

    card: dict
    encoder: nn.Module
    decoder: nn.Sequential
    loads: nn.Sequential
    f_inv: nn.Sequential
    forecast: NeuralODEStep
    Q: np.ndarray
    xi_eq: np.ndarray
    #: (N, n) float64 latent states of the training split (``recovery_catalogue``), or None
    catalogue: np.ndarray | None = None
    crop_x: np.ndarray = field(init=False)
    crop_y: np.ndarray = field(init=False)
    sensor_fractions: np.ndarray = field(init=False)
    body_outline: np.ndarray | None = field(init=False)

    def __post_init__(self) -> None:
        g = self.card["grid"]
        self.crop_x = np.asarray(g["x"], dtype=np.float64)
        self.crop_y = np.asarray(g["y"], dtype=np.float64)
        self.sensor_fractions = np.asarray(g["sensor_fraction"], dtype=np.float64)
        bo = g.get("body_outline")
        self.body_outline = None if bo is None else np.asarray(bo, dtype=np.float64)
        self.Q = np.asarray(self.Q, dtype=np.float64)
        self.xi_eq = np.asarray(self.xi_eq, dtype=np.float64)

    @property
    def cp_model_error(self) -> np.ndarray | None:
        """Per-sensor representation-error variance of the pressure head (normalised Cp units;
        card ``observation_error``, measured on the validation split), or None for older cards."""
        block = self.card.get("observation_error")
        return None if block is None else np.asarray(block["cp_variance"], dtype=np.float64)

    @property
    def loads_model_error(self) -> dict[str, float] | None:
        """Representation-error variance of each loads-head output in physical units² (C_L, C_D,
        alpha, alpha_dot; card ``observation_error.loads_variance``, measured on the validation
        split by ``training.train.calibration``), or None for cards without it."""
        v = (self.card.get("observation_error") or {}).get("loads_variance")
        return None if v is None else {k: float(x) for k, x in v.items()}

    @property
    def vorticity_model_error(self) -> np.ndarray | None:
        """Per crop column (nx,): the decoder's representation-error variance on that column
        (normalised vorticity; card ``observation_error``, validation split), or None for cards
        without it (trained before the slices' model error existed)."""
        v = (self.card.get("observation_error") or {}).get("vorticity_variance_per_column")
        return None if v is None else np.asarray(v, dtype=np.float64)

    # what estimator_fmu.fastpath / observations use -------------------------------------------
    @property
    def vorticity(self) -> nn.Sequential:
        return self.decoder

    @property
    def pressure(self) -> nn.Sequential:
        return pressure_head(self.loads)

    @property
    def n(self) -> int:
        return int(self.card["architecture"]["latent_dim"])

    @property
    def field_shape(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.card["architecture"]["field_shape"])

    def modules(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "decoder": self.decoder, "loads": self.loads,
                "f_inv": self.f_inv, "forecast": self.forecast}

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Flat ``"<net>.<param>"`` → tensor (what the safetensors file holds)."""
        out = {}
        for net, m in self.modules().items():
            for k, v in m.state_dict().items():
                out[f"{net}.{k}"] = v.detach().to(torch.float32).contiguous()
        return out

    # normalisation ---------------------------------------------------------------------------
    def normalise(self, name: str, values):
        return normalise(self.card["normalisation"], name, values)

    def denormalise(self, name: str, values):
        return denormalise(self.card["normalisation"], name, values)

    def encode_truth(self, vorticity, alpha, alpha_dot) -> torch.Tensor:
        """ξ = E(ω, α, α̇) (B, n) float32, no gradient: the encoder on physical snapshots ``vorticity``
        (B, ny, nx) with their true kinematics (B,) each (used only when the architecture has the
        kinematics branch): the one place a true flow becomes a latent state."""
        w = np.asarray(self.normalise("vorticity", vorticity), np.float32)
        kin = None
        if self.card["architecture"]["kinematics"]:
            kin = torch.as_tensor(np.stack([self.normalise("alpha", np.asarray(alpha)),
                                            self.normalise("alpha_dot", np.asarray(alpha_dot))], 1),
                                  dtype=torch.float32)
        with torch.no_grad():
            return self.encoder(torch.as_tensor(w[:, None]), kin)

    def denormalise_spread(self, name: str, std):
        """A standard deviation in network units → physical units (the scale only, no shift)."""
        return std * abs(_constants(self.card["normalisation"], name)[1])


def _constants(norm: dict, name: str):
    if name not in NORMALISED:
        raise ConfigError("name", name, f"one of {NORMALISED}")
    c = norm[name]
    if name == "vorticity":
        return 0.0, float(c["scale"])
    if name in ("alpha", "alpha_dot"):
        lo, hi = float(c["low"]), float(c["high"])
        return 0.5 * (lo + hi), 0.5 * (hi - lo)  # α̃ = 2(α − low)/(high − low) − 1
    mean, std = c["mean"], c["std"]
    return np.asarray(mean, dtype=np.float64), np.asarray(std, dtype=np.float64)


def _as(values, arr):
    if isinstance(values, torch.Tensor):
        return torch.as_tensor(arr, dtype=values.dtype, device=values.device)
    return arr


def normalise(norm: dict, name: str, values):
    """Physical → network units for ``name`` (numpy arrays or torch tensors)."""
    shift, scale = _constants(norm, name)
    return (values - _as(values, shift)) / _as(values, scale)


def denormalise(norm: dict, name: str, values):
    """Network → physical units for ``name``."""
    shift, scale = _constants(norm, name)
    return values * _as(values, scale) + _as(values, shift)


# ------------------------------------------------------------------------------- building
def build_model(card: dict, state: dict[str, torch.Tensor] | None = None, *,
                path: object = "<card>") -> TrainedModel:
    """A :class:`TrainedModel` with the card's architecture; ``state`` (flat names) loaded
    strictly when given (mismatches raise :class:`ArtifactMismatchError`)."""
    check_card(card, path)
    arch = card["architecture"]
    nets = build_networks(arch, seed=0)
    fc = card["forecast"]
    forecast = NeuralODEStep(nets["rhs"], float(fc["dt"]), fc["integrator"])
    n = int(arch["latent_dim"])
    model = TrainedModel(card=card, encoder=nets["encoder"], decoder=nets["decoder"],
                         loads=nets["loads"], f_inv=nets["f_inv"], forecast=forecast,
                         Q=np.asarray(card["process_noise"]["Q"], dtype=np.float64).reshape(n, n),
                         xi_eq=np.asarray(card["initial_latent"]["mean"], dtype=np.float64))
    if state is not None:
        expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
        got = {k: tuple(v.shape) for k, v in state.items()}
        missing = sorted(set(expected) - set(got))
        extra = sorted(set(got) - set(expected))
        if missing or extra:
            raise ArtifactMismatchError(path, f"weights lack {missing[:5]} ({len(missing)} in all) "
                                        f"and have unexpected {extra[:5]} ({len(extra)} in all)",
                                        f"exactly the {len(expected)} tensors of the card's "
                                        f"architecture")
        for k, shape in expected.items():
            if got[k] != shape:
                raise ArtifactMismatchError(path, f"tensor {k!r} has shape {got[k]}",
                                            f"{shape} from the card's architecture")
            if state[k].dtype != torch.float32:
                raise ArtifactMismatchError(path, f"tensor {k!r} has dtype {state[k].dtype}",
                                            "float32")
        for net, m in model.modules().items():
            sub = {k[len(net) + 1:]: v for k, v in state.items() if k.startswith(net + ".")}
            m.load_state_dict(sub, strict=True)
    for m in model.modules().values():
        m.to(torch.float32).eval().requires_grad_(False)
    return model


def check_card(card: dict, path: object = "<card>") -> Card:
    """Schema checks of a card (raises :class:`ArtifactSchemaError`); the card typed once
    (:class:`latentgust_contract.card.Card`: what the contract carries is checked there, the
    architecture and the arrays here)."""
    try:
        check_keys(card)
    except ContractError as err:
        raise ArtifactSchemaError(path, err.value, err.expected) from None
    try:
        arch = check_architecture(card["architecture"])
    except ConfigError as err:
        raise ArtifactSchemaError(path, f"architecture: {err}", "a valid architecture") from err
    try:
        typed = Card.from_dict(card)
    except ContractError as err:
        raise ArtifactSchemaError(path, err.value, err.expected) from None
    n = int(arch["latent_dim"])
    Q = np.asarray(card["process_noise"].get("Q"), dtype=np.float64)
    if Q.shape != (n, n):
        raise ArtifactSchemaError(path, f"process_noise.Q has shape {Q.shape}", f"({n}, {n})")
    xi = np.asarray(card["initial_latent"].get("mean"), dtype=np.float64)
    if xi.shape != (n,):
        raise ArtifactSchemaError(path, f"initial_latent.mean has shape {xi.shape}", f"({n},)")
    if "recovery_catalogue" in card:  # optional: cards written before 2026-12-24 lack it
        rc = card["recovery_catalogue"]
        if not (isinstance(rc, dict) and isinstance(rc.get("file"), str) and "/" not in rc["file"]
                and isinstance(rc.get("sha256"), str) and isinstance(rc.get("n_states"), int)
                and rc["n_states"] >= 10):
            raise ArtifactSchemaError(path, f"recovery_catalogue {str(rc)[:120]}",
                                      "a block with file (a name in the model folder), sha256 and n_states ≥ 10")
    if "observation_error" in card:  # optional: cards written before 2026-12-15 lack it
        v = np.asarray(card["observation_error"].get("cp_variance"), dtype=np.float64)
        if v.shape != (int(arch["n_sensors"]),) or not np.all(np.isfinite(v) & (v >= 0)):
            raise ArtifactSchemaError(path, f"observation_error.cp_variance {v.tolist()}",
                                      f"{arch['n_sensors']} finite variances ≥ 0")
        lv = card["observation_error"].get("loads_variance")
        if lv is not None and not (isinstance(lv, dict) and set(lv) == {"C_L", "C_D", "alpha", "alpha_dot"}
                                   and all(isinstance(x, int | float) and math.isfinite(x) and x >= 0
                                           for x in lv.values())):
            raise ArtifactSchemaError(path, f"observation_error.loads_variance {lv!r}",
                                      "finite variances ≥ 0 for exactly C_L, C_D, alpha, alpha_dot")
        col = card["observation_error"].get("vorticity_variance_per_column")
        if col is not None:
            col = np.asarray(col, dtype=np.float64)
            nx = int(arch["field_shape"][1])
            if col.shape != (nx,) or not np.all(np.isfinite(col) & (col >= 0)):
                raise ArtifactSchemaError(path, f"observation_error.vorticity_variance_per_column of shape "
                                          f"{col.shape}", f"{nx} finite variances ≥ 0 (one per crop column)")
    return typed


# ------------------------------------------------------------------------------- save / load
def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def save_model(folder: str | os.PathLike, model: TrainedModel, card: dict) -> Path:
    """Write ``card`` (with the model's Q and ξ_eq filled in) and the model's weights to
    ``folder`` atomically (temporary folder + rename; an existing model is replaced).
    The card is validated against the weights first; returns the folder."""
    from safetensors.torch import save_file

    folder = Path(folder)
    card = _jsonable(copy.deepcopy(card))
    card.setdefault("schema_version", SCHEMA_VERSION)
    card.setdefault("process_noise", {})["Q"] = np.asarray(model.Q, np.float64).tolist()
    card.setdefault("initial_latent", {})["mean"] = np.asarray(model.xi_eq, np.float64).tolist()
    state = model.state_dict()
    build_model(card, state, path=folder)  # validates card and weights before anything is written
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.with_name(f".{folder.name}.tmp-{uuid.uuid4().hex[:8]}")
    old = folder.with_name(f".{folder.name}.old-{uuid.uuid4().hex[:8]}")
    try:
        tmp.mkdir()
        save_file(state, str(tmp / WEIGHTS), metadata={"schema_version": str(SCHEMA_VERSION)})
        with open(tmp / CARD, "w") as f:
            json.dump(card, f, indent=1, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        if folder.exists():
            os.rename(folder, old)
        os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not folder.exists():
            os.rename(old, folder)
        raise
    shutil.rmtree(old, ignore_errors=True)
    model.card = card
    return folder


def read_card(folder: str | os.PathLike) -> dict:
    """The card of a model folder (JSON checks only; :func:`load_model` validates fully)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ArtifactNotFoundError(folder, "no such model folder", f"a folder with {CARD} and {WEIGHTS}")
    path = folder / CARD
    if not path.is_file():
        raise ArtifactNotFoundError(path, "missing", "the model card card.json")
    try:
        with open(path) as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ArtifactCorruptError(path, f"not valid JSON ({err})", "a JSON model card") from err


def load_model(folder: str | os.PathLike) -> TrainedModel:
    """Load and validate a model folder (raises the ``Artifact*Error`` classes)."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(folder)
    card = read_card(folder)
    check_card(card, folder / CARD)
    wpath = folder / WEIGHTS
    if not wpath.is_file():
        raise ArtifactNotFoundError(wpath, "missing", "the network weights weights.safetensors")
    try:
        state = load_file(str(wpath))
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise ArtifactCorruptError(wpath, f"unreadable ({type(err).__name__}: {err})",
                                   "a complete safetensors file") from err
    model = build_model(card, state, path=wpath)
    if "recovery_catalogue" in card:
        model.catalogue = load_catalogue(folder, card)
    return model


def load_catalogue(folder: Path, card: dict) -> np.ndarray:
    """The (N, n) float64 catalogue states the card's ``recovery_catalogue`` block names (its file in
    ``folder``, tensor ``xi`` float16, its sha256 checked): ``estimator_fmu.recovery``."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    block = card["recovery_catalogue"]
    path = folder / block["file"]
    if not path.is_file():
        raise ArtifactNotFoundError(path, "missing", "the recovery catalogue the card's recovery_catalogue names")
    data = path.read_bytes()
    if hashlib.sha256(data).hexdigest() != block["sha256"]:
        raise ArtifactCorruptError(path, "sha256 differs from the card's recovery_catalogue.sha256",
                                   "the catalogue file written with the card")
    try:
        xi = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise ArtifactCorruptError(path, f"unreadable ({type(err).__name__}: {err})", "a safetensors file") from err
    n = int(card["architecture"]["latent_dim"])
    x = xi.get("xi")
    want = (int(block["n_states"]), n)
    if set(xi) != {"xi"} or x.dtype != np.float16 or x.shape != want or not np.all(np.isfinite(x)):
        raise ArtifactMismatchError(path, f"tensors {sorted(xi)}" + ("" if x is None else f", xi {x.dtype} {x.shape}"),
                                    f"one finite float16 tensor xi of shape {want}")
    return x.astype(np.float64)


__all__ = ["CARD", "CARD_KEYS", "LOADS_OUTPUTS", "SCHEMA_VERSION", "WEIGHTS", "TrainedModel",
           "build_model", "check_card", "denormalise", "load_model", "normalise", "read_card",
           "save_model"]
