"""Named errors of the co-simulation master (each says what was expected)."""

from __future__ import annotations

from latentgust_contract.errors import CosimError  # the base of every error raised by the co-simulation

__all__ = ["CosimError", "FMUCallError", "FMUFileError", "ModelCardMismatchError", "ModelNotFoundError",
           "SliceMismatchError"]


class ModelNotFoundError(CosimError, FileNotFoundError):
    """The model artifact the run needs is absent."""


class ModelCardMismatchError(CosimError, ValueError):
    """The solver FMU's grid or sensors differ from what the model was trained on."""

    def __init__(self, mismatches: list[str]):
        self.mismatches = mismatches
        super().__init__("solver FMU does not match the model card: " + "; ".join(mismatches))


class SliceMismatchError(CosimError, ValueError):
    """The vorticity slices the estimator assimilates are not the solver FMU's slices (their x, or
    the crop column either side reads)."""

    def __init__(self, mismatches: list[str]):
        self.mismatches = mismatches
        super().__init__("solver FMU slices do not match the estimator's: " + "; ".join(mismatches))


class FMUCallError(CosimError, RuntimeError):
    """An FMI call returned a non-OK status (carries the status and the FMU's log messages)."""

    def __init__(self, instance: str, call: str, status: int, messages: list[str]):
        self.instance, self.call, self.status, self.messages = instance, call, status, messages
        names = {1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal"}
        text = "; ".join(messages[-3:]) if messages else "no message"
        super().__init__(f"{instance}: {call} returned {names.get(status, status)}: {text}")


class FMUFileError(CosimError, ValueError):
    """A file given as an FMU cannot be read as one (not a zip, no model description)."""
