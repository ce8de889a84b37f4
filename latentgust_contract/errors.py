"""The contract's one error: a value that breaks the contract, named with what was expected."""

from __future__ import annotations


class ContractError(ValueError):
    """A value does not fit the contract (names the argument, the value and what was expected)."""

    def __init__(self, argument: str, value: object, expected: str):
        self.argument, self.value, self.expected = argument, value, expected
        super().__init__(f"{argument}: got {plain(value)!r}, expected {expected}")


def plain(value: object) -> object:
    """A value as the user wrote it: a NumPy scalar as the Python number it holds, an array as
    nested lists, a list or tuple with its items made plain (no ``np.float64(…)`` or ``array(…)``
    in a message)."""
    ndim = None if isinstance(value, type) else getattr(value, "ndim", None)  # a class (np.int32): as it is
    if ndim == 0 and hasattr(value, "item"):
        return value.item()
    if isinstance(ndim, int) and hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, list):
        return [plain(v) for v in value]
    if type(value) is tuple:
        return tuple(plain(v) for v in value)
    return value


class CosimError(Exception):
    """Base class of every error of a co-simulation's set-up or run (``orchestration`` re-exports it;
    defined here because the case spec, :class:`~latentgust_contract.case.CosimCase`, is the contract's)."""
