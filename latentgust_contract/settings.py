"""The estimator's settings (paper §3.1 defaults): the typed form of the estimator FMU's
parameters. Every field that is an FMI parameter is generated from its row of the signal table
(:data:`~latentgust_contract.signals.ESTIMATOR`, the row whose ``setting`` names it: type, default,
range); the others (:data:`EXTRA`) are written here."""

from __future__ import annotations

import math
from dataclasses import field, make_dataclass

from .errors import ContractError
from .records import JsonRecord
from .signals import ESTIMATOR, PY_TYPE

#: the settings fields generated from the signal table → their rows
ROWS = {s.setting: s for s in ESTIMATOR if s.setting is not None and s.setting != "process_noise_variance"}
#: the fields that are no FMI parameter of their own (or differ from it)
EXTRA = (("initial_latent", tuple[float, ...] | None, None),  # FMI: a JSON string; None: the card's steady state
         ("slices", tuple[float, ...], ()),  # FMI: a JSON string
         ("piv", bool, False),  # FMI: piv_file non-empty
         ("process_noise_variance", float | None, None))  # FMI 0 ↦ None: the card's Q; v > 0: Q = v·I


class _Settings(JsonRecord):
    """Filter settings. ``noise_variance_cp`` is in normalised Cp units; ``model_error`` True adds
    the card's per-sensor representation error of the pressure head (``observation_error.cp_variance``,
    same units) to it, so Σ_y = (noise + model error) per sensor; ``initial_latent`` None: the card's
    encoded steady state; the initial ensemble is N(initial_latent + initial_bias, initial_variance I).
    ``slices``: x (c) of the vertical vorticity slices assimilated besides the pressure (empty:
    pressure only), each the crop column :func:`~latentgust_contract.geometry.nearest_column` picks;
    ``noise_variance_vorticity`` is in normalised vorticity units (ω / the card's vorticity scale;
    physical variance = value · scale²). ``piv`` True assimilates a PIV field besides the pressure:
    every crop node is in the operator, and the nodes a reading leaves NaN (the body, its shadow,
    outside the light sheet) drop out of that cycle's analysis; its Σ_y is
    ``noise_variance_vorticity`` (plus the model error). Slices and PIV exclude each other.
    ``process_noise_variance`` None: the card's Q; a value v: Q = v·I (normalised latent units).
    The other fields: see the signal table's descriptions."""

    def __post_init__(self) -> None:
        for name, row in ROWS.items():
            row.check(getattr(self, name), name)
        v = self.process_noise_variance
        if v is not None and not (isinstance(v, float | int) and not isinstance(v, bool) and math.isfinite(v)
                                  and v > 0):
            raise ContractError("process_noise_variance", v, "None (the card's Q) or a positive finite variance")
        try:
            xs = tuple(float(v) for v in self.slices)
        except (TypeError, ValueError):
            raise ContractError("slices", self.slices, "a sequence of slice x positions (c)") from None
        if not all(math.isfinite(v) for v in xs):
            raise ContractError("slices", self.slices, "finite x positions")
        object.__setattr__(self, "slices", xs)
        if self.initial_latent is not None:
            try:
                object.__setattr__(self, "initial_latent", tuple(float(v) for v in self.initial_latent))
            except (TypeError, ValueError):
                raise ContractError("initial_latent", self.initial_latent, "a sequence of numbers") from None
        if not isinstance(self.piv, bool):
            raise ContractError("piv", self.piv, "True or False")
        if self.piv and xs:
            raise ContractError("piv", True, "no slices as well (a PIV field holds them): slices () or piv False")

    def filter_options(self) -> dict:
        """The :class:`estimator_fmu.filters.EnKF` arguments the table routes to the filter."""
        return {row.filter: getattr(self, name) for name, row in ROWS.items() if row.filter is not None}


EstimatorSettings = make_dataclass(
    "EstimatorSettings",
    [(name, PY_TYPE[row.type], field(default=row.default)) for name, row in ROWS.items()]
    + [(name, tp, field(default=d)) for name, tp, d in EXTRA],
    bases=(_Settings,), frozen=True)
EstimatorSettings.__module__ = __name__
EstimatorSettings.__doc__ = _Settings.__doc__
