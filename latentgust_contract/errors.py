"""The contract's one error: a value that breaks the contract, named with what was expected."""

from __future__ import annotations


class ContractError(ValueError):
    """A value does not fit the contract (names the argument, the value and what was expected)."""

    def __init__(self, argument: str, value: object, expected: str):
        self.argument, self.value, self.expected = argument, value, expected
        super().__init__(f"{argument}: got {plain(value)!r}, expected {expected}")


def plain(value: object) -> object:
    """A value as the user wrote it: a NumPy scalar as the Python number it holds (no
    ``np.float64(…)`` in a message)."""
    if getattr(value, "ndim", None) == 0 and hasattr(value, "item"):
        return value.item()
    return value


class CosimError(Exception):
    """Base class of every error of a co-simulation's set-up or run (``orchestration`` re-exports it;
    defined here because the case spec, :class:`~latentgust_contract.case.CosimCase`, is the contract's)."""
