"""The case spec of one co-simulation (:class:`CosimCase`): the gust and ramp, the sensors, the
step order and the estimator's settings. The fields that set an estimator parameter are generated
from the signal table (the rows with ``case``: name, type, default, range), so each default and
range is written once; the others are written here and checked in ``__post_init__``, before any
FMU loads."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import Field, field, fields, make_dataclass

from .errors import ContractError, CosimError
from .records import JsonRecord
from .signals import ESTIMATOR, N_SLICES, PY_TYPE

SLICE_CHOICES = {"none": 0, "0": 0, "1": 1, "2": 2, "3": 3}


class CaseError(CosimError, ContractError):
    """A case field is out of range (names the field, the value and what was expected)."""


def slice_choice(value) -> int | tuple[float, ...]:
    """Normalise a slice choice: 'none' / '1' / '3' / an int 0…3 → the count; a sequence of x → a
    tuple of floats (at most 3, finite, distinct). Raises :class:`CaseError`."""
    want = "'none', a count 0…3 ('1': x = −0.3, '3': all three) or a sequence of ≤ 3 slice x positions"
    if isinstance(value, str):
        if value.strip().lower() not in SLICE_CHOICES:
            raise CaseError("slices", value, want)
        return SLICE_CHOICES[value.strip().lower()]
    if isinstance(value, bool):
        raise CaseError("slices", value, want)
    if hasattr(value, "__index__") and not isinstance(value, Sequence):  # int, numpy integer
        if not 0 <= int(value) <= N_SLICES:
            raise CaseError("slices", value, want)
        return int(value)
    try:
        xs = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise CaseError("slices", value, want) from None
    if len(xs) > N_SLICES or not all(math.isfinite(v) for v in xs) or len(set(xs)) != len(xs):
        raise CaseError("slices", value, f"{want} (finite, distinct)")
    return xs


#: CosimCase fields generated from the signal table → their rows
ROWS = {s.case: s for s in ESTIMATOR if s.case is not None and s.case != "field_every"}


def _positive(name: str, v) -> None:
    if isinstance(v, bool) or not isinstance(v, float | int) or not (math.isfinite(v) and v > 0):
        raise CaseError(name, v, "a positive finite number")


class _Case(JsonRecord):
    """One co-simulated case. Gust/ramp parameters as in the dataset (σ = σ_x = σ_y);
    ``grid`` None takes Re, Δx, domain and crop from the model card (the master then still
    checks what the solver FMU reports). ``noise_variance`` is the estimator's Σ_y and, with
    ``sensor_noise`` True, the variance of the simulated sensor noise, both in the card's
    normalised Cp units (physical σ_i = √variance · cp_std_i). ``model_error`` True (default) makes the
    estimator add the card's pressure-head representation error to its Σ_y (not to the sensors).

    ``slices``: the vorticity slices assimilated besides the pressure — 'none'/0, a count (1: x = −0.3,
    3: x = −0.3, 0.5, 1.1: the first k of the solver FMU's ``slice_x``) or a tuple of x positions
    (each one of the solver's); normalised to an int or a tuple of floats. ``slice_noise_variance``
    is the estimator's vorticity Σ_y and (with ``sensor_noise``) the simulated slice noise, in the
    card's normalised vorticity units (physical σ = √variance · vorticity_scale); the slice noise
    has its own generator (``slice_sensor_seed``), so the Cp readings do not change with slices.

    ``piv``: a PIV field of the crop assimilated besides the pressure (not with slices) — 'none',
    'full' (every crop node) or 'shadow' (the light sheet comes from ``piv_sheet``, 'above' by
    default: the body and the shadow it casts at the solver's true α are not measured). Its noise
    is ``slice_noise_variance`` (normalised vorticity; the paper's 1e−1), drawn with
    ``slice_sensor_seed``. ``pressure`` False sends no Cp to the estimator (vorticity only).
    ``field_std`` also records the ensemble std of the decoded vorticity (M decodes per snapshot).
    ``process_noise_variance`` 0: the card's Q; v > 0: Q = v·I. The estimator fields (ensemble_size,
    variant, noise_variance, filter_seed, …) are described by their signal-table rows."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "slices", slice_choice(self.slices))
        for name, row in ROWS.items():
            try:
                row.check(getattr(self, name), name)
            except ContractError as err:
                raise CaseError(name, err.value, err.expected) from None
        for name in ("sigma", "t_final"):
            _positive(name, getattr(self, name))
        for name in ("K", "Dy", "y0", "t0", "sensor_bias"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, float | int) or not math.isfinite(v):
                raise CaseError(name, v, "a finite number")
        if self.piv not in ("none", "full", "shadow"):
            raise CaseError("piv", self.piv, "'none', 'full' or 'shadow'")
        if self.piv_sheet not in ("above", "below"):
            raise CaseError("piv_sheet", self.piv_sheet, "'above' or 'below'")
        if self.piv != "none" and self.slices not in (0, ()):
            raise CaseError("piv", self.piv, f"no slices with it (slices = {self.slices!r}): a PIV field holds the "
                            "slices; choose one")
        if self.piv != "none" and self.order != "gauss-seidel":
            raise CaseError("piv", self.piv, "order = 'gauss-seidel' (the PIV field is exchanged through a file "
                            "after the solver's step)")
        if not isinstance(self.pressure, bool) or (not self.pressure and self.piv == "none" and
                                                   self.slices in (0, ())):
            raise CaseError("pressure", self.pressure, "True, or False with PIV or slices (something must be "
                            "observed)")
        if self.order not in ("gauss-seidel", "jacobi", "jacobi-chain"):
            raise CaseError("order", self.order, "'gauss-seidel', 'jacobi' or 'jacobi-chain'")
        if self.order == "jacobi-chain" and self.slices not in (0, ()):
            raise CaseError("order", self.order, "pressure only (the chain is solver → sensor → estimator)")
        if not (isinstance(self.field_every, int) and not isinstance(self.field_every, bool) and self.field_every >= 1):
            raise CaseError("field_every", self.field_every, "an integer ≥ 1")
        d = self.dropout
        if isinstance(d, bool) or not isinstance(d, float | int) or not (0.0 <= d < 1.0):
            raise CaseError("dropout", self.dropout, "a probability in [0, 1)")

    @classmethod
    def from_dict(cls, d: dict):
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise CaseError("case", extra, f"only the fields {sorted(known)}")
        return cls(**d)


_OWN = [
    ("name", str, "fig5"),
    ("K", float, 1.125),
    ("Dy", float, 0.58),
    ("sigma", float, 0.08),
    ("y0", float, 0.07),
    ("t0", float, 0.5),
    ("t_final", float, 6.0),
    ("motion", str, "ramp"),
    ("start", str, "steady"),
    ("grid", dict | None, None),
    ("sensor_noise", bool, True),
    ("sensor_bias", float, 0.0),
    ("dropout", float, 0.0),
    ("sensor_seed", int, 1),
    ("field_every", int, 5),
    ("field_std", bool, False),
    ("substeps", int, 0),
    ("order", str, "gauss-seidel"),
    ("solver_parameters", dict, field(default_factory=dict)),
    ("slices", int | tuple[float, ...] | str, 0),
    ("slice_sensor_seed", int, 2),
    ("piv", str, "none"),
    ("piv_sheet", str, "above"),
    ("pressure", bool, True),
]

CosimCase = make_dataclass(
    "CosimCase",
    [(n, t, d if isinstance(d, Field) else field(default=d)) for n, t, d in _OWN]
    + [(name, PY_TYPE[row.type], field(default=row.default)) for name, row in ROWS.items()],
    bases=(_Case,), frozen=True)
CosimCase.__module__ = __name__
CosimCase.__doc__ = _Case.__doc__


def _flag_rows(selected) -> list:
    rows = [s for s in ESTIMATOR if s.flag is not None and (not selected or s.flag in selected)]
    missing = sorted(set(selected) - {s.flag for s in rows})
    if missing:
        raise ValueError(f"no signal-table row has the flag(s) {missing}")
    return rows


def add_flags(parser, *selected: str) -> None:
    """Add the command-line flags of the signal table (all, or the ``selected`` ones, e.g.
    '--ensemble') to an ``argparse`` parser: the destination is the :class:`CosimCase` field, the
    default the case's, the help the row's description and range. Boolean rows get
    ``--name/--no-name``. :func:`flag_values` reads them back."""
    import argparse

    defaults = {f.name: f.default for f in fields(CosimCase)}
    for s in _flag_rows(selected):
        d = defaults[s.case]
        rng = "" if s.range is None else f"; {s.range.text(integer=s.type == 'Integer')}"
        text = f"{s.description} (default {d!r}{rng})".replace("%", "%%")
        if s.type == "Boolean":
            parser.add_argument(s.flag, dest=s.case, action=argparse.BooleanOptionalAction, default=d, help=text)
        else:
            parser.add_argument(s.flag, dest=s.case, type=PY_TYPE[s.type], default=d, help=text,
                                metavar=s.flag.lstrip("-").upper().replace("-", "_"))


def in_flags(err: Exception, fields_set: set[str] | dict) -> str:
    """``err``'s message with a :class:`CaseError`'s field named by the flag that set it, when the
    command's flags set that field (``fields_set``): ``--seed: got -1, …`` for ``filter_seed``,
    ``--t-final`` for ``t_final`` (messages in the user's words)."""
    text, name = str(err), getattr(err, "argument", None)
    if not isinstance(err, CaseError) or name not in fields_set or not text.startswith(f"{name}:"):
        return text
    flag = next((s.flag for s in ESTIMATOR if s.case == name and s.flag), "--" + name.replace("_", "-"))
    return flag + text[len(name):]


def flag_values(args, *selected: str) -> dict:
    """The :class:`CosimCase` fields the flags of :func:`add_flags` set."""
    return {s.case: getattr(args, s.case) for s in _flag_rows(selected)}
