"""The model card as the contract sees it: :class:`Card` (the card.json as loaded and validated
once) and :class:`CardSummary` (what crosses FMI as the estimator's ``card_summary`` string and
what a master checks the solver against and builds its sensors from).

The card is written by ``training/train/pipeline.py`` and checked here for everything the
contract carries (schema version, keys, grid against the architecture, sensors, normalisation,
forecast step); ``estimator_fmu.artifact.check_card`` adds the architecture and the arrays
(process noise, initial latent state, observation error) and returns the :class:`Card`.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields

from .errors import ContractError
from .geometry import naca0012_outline

SCHEMA_VERSION = 1
#: the shipped model every default run uses (relative to the repository root; the Makefile's MODEL
#: names the same folder, a test keeps the two equal)
SHIPPED_MODEL = "models/latentgust-cpu-v3"
#: top-level card keys; each must be present
CARD_KEYS = ("schema_version", "name", "created", "software_version", "config", "architecture",
             "dataset", "split", "grid", "normalisation", "forecast", "process_noise",
             "initial_latent", "noise_units", "metrics", "training")
NORMALISED = ("vorticity", "cp", "cl", "cd", "alpha", "alpha_dot")
#: the solver's default pitch pivot (solver_fmu.config.MotionConfig().pivot): what cards older than
#: their ``grid.pivot`` entry were trained with
DEFAULT_PIVOT = (0.25, 0.0)


def _plain(v, limit: int = 40):
    """A value short enough for a one-line message (a long list or dict is cut)."""
    text = repr(v)
    return v if len(text) <= limit else text[:limit] + "…"


def _bad(detail: str, expected: str) -> ContractError:
    return ContractError("card", detail, expected)


def _floats(v) -> tuple[float, ...]:
    return tuple(float(a) for a in v)


def check_keys(card) -> None:
    """The card is a JSON object of this schema version with every top-level key."""
    if not isinstance(card, dict):
        raise _bad(f"card is a {type(card).__name__}", "a JSON object")
    if card.get("schema_version") != SCHEMA_VERSION:
        raise _bad(f"schema_version {card.get('schema_version')!r}", f"{SCHEMA_VERSION}")
    missing = [k for k in CARD_KEYS if k not in card]
    if missing:
        raise _bad(f"card lacks {missing}", f"all keys {list(CARD_KEYS)}")


@dataclass(frozen=True)
class CardSummary:
    """The card's grid, crop nodes, sensors, body, forecast step and normalisation scales.
    ``body_outline`` (n, 2) and ``pivot`` are the card's, or — for cards whose data stored none —
    the solver's default body at the card's Δx and its default pivot."""

    name: str
    reynolds: float
    dx: float
    domain: tuple[float, ...]
    crop: tuple[float, ...]
    crop_x: tuple[float, ...]
    crop_y: tuple[float, ...]
    sensor_fraction: tuple[float, ...]
    dt: float
    cp_std: tuple[float, ...]
    vorticity_scale: float
    pivot: tuple[float, float] = DEFAULT_PIVOT
    wake: dict | None = None  # WakeConfig fields; None: vorticity dropped at the edge
    body_outline: tuple[tuple[float, float], ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        for name in ("domain", "crop", "crop_x", "crop_y", "sensor_fraction", "cp_std", "pivot"):
            object.__setattr__(self, name, _floats(getattr(self, name)))
        object.__setattr__(self, "body_outline", tuple(_floats(p) for p in self.body_outline))
        for name in ("reynolds", "dx", "dt", "vorticity_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, float | int) or not (math.isfinite(v) and v > 0):
                raise ContractError(f"card summary {name}", v, "a positive finite number")
            object.__setattr__(self, name, float(v))
        if len(self.crop) != 4 or len(self.domain) != 4:
            raise ContractError("card summary crop/domain", (self.crop, self.domain), "4 numbers each")
        if len(self.cp_std) != len(self.sensor_fraction):
            raise ContractError("card summary cp_std", len(self.cp_std),
                                f"{len(self.sensor_fraction)} (one per sensor)")
        if not self.body_outline:
            object.__setattr__(self, "body_outline", naca0012_outline(self.dx))

    @property
    def crop_nx(self) -> int:
        return len(self.crop_x)

    @property
    def crop_ny(self) -> int:
        return len(self.crop_y)

    @classmethod
    def from_card(cls, card: dict) -> CardSummary:
        """The summary of a card.json's content (no other checks: see :meth:`Card.from_dict`)."""
        g = card["grid"]
        return cls(name=card.get("name", ""), reynolds=g["reynolds"], dx=g["dx"], domain=g["domain"], crop=g["crop"],
                   crop_x=g["x"], crop_y=g["y"], sensor_fraction=g["sensor_fraction"], dt=card["forecast"]["dt"],
                   cp_std=card["normalisation"]["cp"]["std"],
                   vorticity_scale=card["normalisation"]["vorticity"]["scale"],
                   pivot=DEFAULT_PIVOT if g.get("pivot") is None else g["pivot"], wake=g.get("wake"),
                   body_outline=g.get("body_outline") or ())

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update({k: [list(p) for p in v] if k == "body_outline" else list(v)
                  for k, v in d.items() if isinstance(v, tuple)})
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> CardSummary:
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise ContractError("card summary", extra, f"only the fields {sorted(known)}")
        return cls(**d)

    @classmethod
    def from_json(cls, text: str) -> CardSummary:
        try:
            d = json.loads(text)
        except ValueError as err:
            raise ContractError("card summary", text[:80], f"a JSON object ({err})") from None
        if not isinstance(d, dict):
            raise ContractError("card summary", text[:80], "a JSON object")
        return cls.from_dict(d)


@dataclass(frozen=True)
class Card:
    """A model card as loaded and validated once: its summary plus the sizes the estimator needs.
    ``raw`` is the card.json content (not compared)."""

    summary: CardSummary
    latent_dim: int
    field_shape: tuple[int, int]
    n_sensors: int
    integrator: str
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_dict(cls, card: dict) -> Card:
        """Check ``card`` (raises :class:`ContractError` with argument 'card') and type it."""
        check_keys(card)
        arch = card["architecture"]
        try:
            n, ny, nx, d = (int(arch["latent_dim"]), int(arch["field_shape"][0]), int(arch["field_shape"][1]),
                            int(arch["n_sensors"]))
        except (KeyError, TypeError, ValueError, IndexError):
            raise _bad(f"architecture {arch!r}", "latent_dim, field_shape [ny, nx] and n_sensors") from None
        g = card["grid"]
        for key in ("x", "y", "sensor_fraction"):
            if key not in g:
                raise _bad(f"grid lacks {key!r}", "x, y, sensor_fraction")
        if len(g["x"]) != nx or len(g["y"]) != ny:
            raise _bad(f"grid has {len(g['y'])} × {len(g['x'])} nodes", f"field_shape {ny} × {nx}")
        if len(g["sensor_fraction"]) != d:
            raise _bad(f"{len(g['sensor_fraction'])} sensor fractions", f"n_sensors = {d}")
        for name in NORMALISED:
            if name not in card["normalisation"]:
                raise _bad(f"normalisation lacks {name!r}", f"all of {NORMALISED}")
        fc = card["forecast"]
        try:
            dt_ok = float(fc.get("dt", 0)) > 0
        except (TypeError, ValueError):
            dt_ok = False
        if fc.get("integrator") not in ("rk4", "euler") or not dt_ok:
            dt, integrator = _plain(fc.get("dt")), _plain(fc.get("integrator"))
            raise _bad(f"forecast.dt = {dt}, forecast.integrator = {integrator}", "dt > 0 and integrator rk4|euler")
        try:
            summary = CardSummary.from_card(card)
        except (KeyError, TypeError) as err:
            raise _bad(f"grid/normalisation entry {err}",
                       "reynolds, dx, domain, crop, cp std, vorticity scale") from None
        except ContractError as err:
            raise _bad(f"{err.argument} {err.value!r}", err.expected) from None
        _check_crop_nodes(summary)
        return cls(summary=summary, latent_dim=n, field_shape=(ny, nx), n_sensors=d, integrator=fc["integrator"],
                   raw=card)


def _check_crop_nodes(s: CardSummary, tol: float = 1e-9) -> None:
    """The crop nodes are the solver's: x_k = crop x_min + k Δx, k < round((x_max − x_min)/Δx)
    (one cell short of the crop's edge), and the same in y (``solver_fmu.Solver.crop_x``)."""
    for axis, nodes, lo, hi in (("x", s.crop_x, s.crop[0], s.crop[1]), ("y", s.crop_y, s.crop[2], s.crop[3])):
        n = round((hi - lo) / s.dx)
        want = [lo + s.dx * k for k in range(n)]
        if len(nodes) != n or any(abs(a - b) > tol for a, b in zip(nodes, want, strict=False)):
            raise _bad(f"grid.crop {list(s.crop)} with dx {s.dx:g} means {n} {axis} nodes from {lo:g}, grid.{axis} has "
                       f"{len(nodes)}" + (f" from {nodes[0]:g}" if nodes else ""),
                       f"grid.crop, grid.dx and grid.{axis} of one grid")


def wake_parameter(fields: dict | None) -> str:
    """The solver FMU's ``wake`` parameter for a card's ``grid.wake`` entry (None: 'drop')."""
    return "drop" if fields is None else json.dumps(fields, sort_keys=True)
