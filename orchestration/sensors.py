"""Sensor model between the solver's Cp outputs and the estimator's inputs: bias, Gaussian
noise, dropout (a dropped reading is NaN, which the estimator treats as missing). Seeded."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SensorModel:
    """reading = Cp + bias + σ·z (z ~ N(0, 1)), NaN with probability ``dropout``.
    ``noise_std`` is per sensor (physical Cp units), or one value for all."""

    noise_std: tuple[float, ...] | float = 0.0
    bias: float = 0.0
    dropout: float = 0.0
    seed: int = 1
    n_sensors: int = 11
    _std: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        std = np.broadcast_to(np.asarray(self.noise_std, float), (self.n_sensors,)).copy()
        if not np.all(np.isfinite(std)) or np.any(std < 0):
            raise ValueError(f"noise_std = {self.noise_std!r}: expected finite values ≥ 0")
        if not (0.0 <= self.dropout < 1.0):
            raise ValueError(f"dropout = {self.dropout!r}: expected a probability in [0, 1)")
        if not math.isfinite(self.bias):
            raise ValueError(f"bias = {self.bias!r}: expected a finite number")
        object.__setattr__(self, "_std", std)

    def generator(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)

    def read(self, cp: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One reading of the (n_sensors,) true Cp; draws noise and dropout from ``rng``."""
        cp = np.asarray(cp, float)
        z = rng.standard_normal(cp.shape)
        drop = rng.random(cp.shape) < self.dropout
        out = cp + self.bias + self._std * z
        out[drop] = np.nan
        return out


@dataclass(frozen=True)
class Observation:
    """What the sensor chain read at one communication point: the Cp reading (NaN = dropped), the
    slice truth and reading (flat, slice-major; None without slices), the truth crop when it was
    read for the PIV, and the PIV reading (None without PIV)."""

    cp: np.ndarray
    slice_truth: np.ndarray | None = None
    slice_reading: np.ndarray | None = None
    crop: np.ndarray | None = None
    piv: np.ndarray | None = None


class PivSensor:
    """The PIV plane's reading of the truth crop: noise of std ``std`` (physical vorticity) on every
    node, NaN where nothing is measured — with ``case.piv`` 'shadow', the body and its shadow at the
    true α (``estimator_fmu.observations.piv_mask``, the mask geometry of the library; the outline
    and pivot are the card summary's, the solver's own NACA 0012 for cards whose data stored none)."""

    def __init__(self, card, case, std: float):
        # the card's crop nodes, body and pivot (the estimator FMU's card_summary), never re-derived
        self.x, self.y = np.asarray(card.crop_x, float), np.asarray(card.crop_y, float)
        self.outline = np.asarray(card.body_outline, float)
        self.pivot = tuple(card.pivot)
        self.case, self.std = case, float(std)
        self.rng = np.random.default_rng(case.slice_sensor_seed)
        self._mask_at: tuple[float, np.ndarray] | None = None  # (α, mask): α is fixed in the shadow study

    def mask(self, alpha: float) -> np.ndarray:
        from estimator_fmu.observations import piv_mask

        if self.case.piv == "full":
            return np.ones((len(self.y), len(self.x)), bool)
        if self._mask_at is None or self._mask_at[0] != alpha:
            self._mask_at = (alpha, piv_mask(self.x, self.y, self.outline, self.pivot, alpha, self.case.piv_sheet))
        return self._mask_at[1]

    def write(self, path: str, truth: np.ndarray, alpha: float) -> np.ndarray:
        """Write the reading of ``truth`` to ``path`` (``.npy``, atomically) and return it."""
        from solver_fmu.files import atomic_path

        from .errors import CosimError

        truth = np.asarray(truth, np.float64)
        if truth.shape != (len(self.y), len(self.x)):
            raise CosimError(f"PIV: the solver's crop is {truth.shape}, the card's {(len(self.y), len(self.x))}")
        f = truth + self.std * self.rng.standard_normal(truth.shape)
        m = self.mask(alpha)
        f[~m] = np.nan
        with atomic_path(path) as tmp:
            np.save(tmp, f)
        return f


@dataclass
class SensorChain:
    """The sensors between the plant and the estimator, built once per run: the pressure sensors,
    the slice sensors (their own generator) and the PIV plane, each with its seeded generator."""

    pressure: SensorModel  # or a SensorUnit (the sensor FMU): the same read(cp, rng)
    slices: SensorModel
    n_slices: int
    piv: PivSensor | None
    piv_file: str
    _rng: np.random.Generator = field(init=False, repr=False)
    _rng_slices: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._rng, self._rng_slices = self.pressure.generator(), self.slices.generator()

    @classmethod
    def build(cls, case, card, n_slices: int, piv_file: str, pressure=None) -> SensorChain:
        """Noise of the case's variances in the card's normalised units (σ_i = √v · cp_std_i; slices
        and PIV: √v · vorticity_scale), or none without ``case.sensor_noise``. ``pressure`` (not None)
        reads the Cp instead of the Python model: the sensor FMU (``sensor_fmu.unit.SensorUnit``)."""
        std = np.sqrt(case.noise_variance) * np.asarray(card.cp_std) if case.sensor_noise else 0.0
        cp = pressure if pressure is not None else SensorModel(
            noise_std=tuple(np.broadcast_to(std, (len(card.cp_std),))), bias=case.sensor_bias,
            dropout=case.dropout, seed=case.sensor_seed, n_sensors=len(card.cp_std))
        sl_std = math.sqrt(case.slice_noise_variance) * card.vorticity_scale if case.sensor_noise else 0.0
        slices = SensorModel(noise_std=sl_std, n_sensors=max(n_slices * card.crop_ny, 1), seed=case.slice_sensor_seed)
        piv = PivSensor(card, case, std=sl_std) if piv_file else None
        return cls(cp, slices, n_slices, piv, piv_file)

    def initial(self, link) -> Observation:
        """Row 0: no reading yet (NaN), the slice truth if any."""
        truth = link.solver.real(link.solver_slice_names) if self.n_slices else None
        return Observation(np.full(self.pressure.n_sensors, np.nan), truth)

    def read(self, link, crop_file: str, with_piv: bool = True) -> Observation:
        """Read the plant now: Cp, then the slices, then (``with_piv``) the PIV field of the truth
        crop at the plant's α, written to the PIV file for the estimator."""
        from latentgust_contract.signals import CP

        cp = self.pressure.read(link.solver.real(CP), self._rng)
        truth = reading = crop = piv = None
        if self.n_slices:
            truth = link.solver.real(link.solver_slice_names)
            reading = self.slices.read(truth, self._rng_slices)
        if with_piv and self.piv is not None:
            crop = np.load(crop_file)
            piv = self.piv.write(self.piv_file, crop, float(link.solver.real(["alpha"])[0]))
        return Observation(cp, truth, reading, crop, piv)
