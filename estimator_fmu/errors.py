"""Named exceptions of the estimator.

Every error says which argument / cycle / quantity is at fault, the value received and what was
expected, so a failed run never returns silent garbage.
"""

from __future__ import annotations

from latentgust_contract.errors import ContractError


class EstimatorError(Exception):
    """Base class of every error raised by :mod:`estimator_fmu`."""


class ShapeError(EstimatorError, ValueError):
    """An array argument has the wrong shape.

    The message names the argument, the shape received and the shape expected.
    """

    def __init__(self, argument: str, received: tuple, expected: str):
        self.argument = argument
        self.received = tuple(received)
        self.expected = expected
        super().__init__(f"{argument}: shape {self.received} does not match expected {expected}")


class ConfigError(EstimatorError, ContractError):
    """A configuration value is out of range (names the argument, value and expectation:
    ``argument``, ``value``, ``expected``); a :class:`latentgust_contract.errors.ContractError`,
    as the settings' own errors are."""


class CycleError(EstimatorError, FloatingPointError):
    """Base of errors raised inside a forecast-analysis cycle (``cycle``, ``quantity``)."""

    def __init__(self, cycle: int | None, quantity: str, detail: str):
        self.cycle = cycle
        self.quantity = quantity
        self.detail = detail
        where = "outside a cycle" if cycle is None else f"at cycle {cycle}"
        super().__init__(f"{where}: {quantity}: {detail}")


class NonFiniteEnsembleError(CycleError):
    """NaN or inf appeared in an ensemble (forecast, observed or analysis)."""


class SingularInnovationError(CycleError):
    """The innovation matrix (Σ_YY + I_d, I_M + BᵀB) or the whitening Σ_y is singular."""


class NonFiniteObservationError(CycleError):
    """The measurement y holds ±inf (NaN is allowed: it marks a missing component)."""


class ArtifactError(EstimatorError):
    """Base of the model-artifact errors: names the folder/file, what is wrong and what was
    expected."""

    def __init__(self, path: object, what: str, expected: str):
        self.path = str(path)
        self.what = what
        self.expected = expected
        super().__init__(f"{self.path}: {what}; expected {expected}")


class ArtifactNotFoundError(ArtifactError, FileNotFoundError):
    """The model folder, its card.json or its weights.safetensors does not exist."""


class ArtifactSchemaError(ArtifactError):
    """card.json has an unknown schema_version, lacks a key or holds an inconsistent value."""


class ArtifactMismatchError(ArtifactError):
    """weights.safetensors disagrees with the card (missing/extra tensor, shape or dtype)."""


class ArtifactCorruptError(ArtifactError):
    """card.json is not valid JSON or weights.safetensors cannot be read (e.g. truncated)."""
