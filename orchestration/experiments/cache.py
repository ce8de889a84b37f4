"""The experiments' piece cache: one NPZ file per piece (arrays and JSON only).

A piece's file ``<root>/<name>.npz`` holds its value's arrays (``a0``, ``a1``, …) and one JSON
entry, ``piece``: the key it was computed under and the value's structure (numbers, text, lists,
tuples, dicts, paths, enums and dataclasses, each array replaced by its entry's name); object
arrays are refused, so ``np.load``'s defaults read it.

The key is a digest of the piece's inputs (:func:`key_of` in :mod:`.common`) and of the source of
the modules that compute it (:func:`source_digest`; by default the runtime packages
:data:`DEFAULT_CODE`): a change in either recomputes the piece, with no version to bump by hand.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import hashlib
import importlib
import importlib.util
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from solver_fmu.files import atomic_path

#: The packages whose source every piece's key includes unless a call names its own: the solver,
#: the estimator, the master and the contract they share (the FMUs are built from all but the master).
DEFAULT_CODE = ("latentgust_contract", "solver_fmu", "estimator_fmu", "orchestration")
#: Which files count as a module's source.
SOURCE_SUFFIXES = (".py", ".c", ".h")
#: Format of a piece file.
FORMAT = "latentgust-piece/1"


class CacheError(Exception):
    """A piece's value cannot be stored (a type the NPZ/JSON form does not hold)."""


@functools.cache
def source_digest(modules: tuple[str, ...]) -> str:
    """Digest of the source files of ``modules`` (packages: every file under them, recursively),
    by path relative to the package's parent and content."""
    h = hashlib.sha256()
    for name in sorted(modules):
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise CacheError(f"code module {name!r}: not importable, so its source cannot key a piece")
        origin = Path(spec.origin)
        if spec.submodule_search_locations:  # a package: all its files
            top = origin.parent
            files = sorted(p for p in top.rglob("*") if p.suffix in SOURCE_SUFFIXES and p.is_file()
                           and "__pycache__" not in p.parts)
        else:
            top, files = origin.parent, [origin]
        for p in files:
            h.update(f"{name}/{p.relative_to(top).as_posix()}\0".encode())
            h.update(p.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:20]


def _qualified(cls: type) -> str:
    return f"{cls.__module__}:{cls.__qualname__}"


def _resolve(path: str) -> type:
    module, _, qual = path.partition(":")
    obj = importlib.import_module(module)
    for part in qual.split("."):
        obj = getattr(obj, part)
    return obj


def encode(value, arrays: dict[str, np.ndarray], where: str = "value"):
    """The JSON form of ``value``; its arrays go into ``arrays`` (named ``a<i>``)."""
    if isinstance(value, enum.Enum):  # before str and int: StrEnum, IntEnum
        return {"__enum__": _qualified(type(value)), "value": encode(value.value, arrays, where)}
    if value is None or isinstance(value, bool | str):
        return value
    if isinstance(value, int | float):
        return value
    if isinstance(value, np.generic):
        return encode(value.item(), arrays, where)
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise CacheError(f"{where}: an array of Python objects ({value.dtype}); store numbers or text")
        name = f"a{len(arrays)}"
        arrays[name] = value
        return {"__array__": name}
    if isinstance(value, Path):
        return {"__path__": str(value)}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"__dataclass__": _qualified(type(value)),
                "fields": {f.name: encode(getattr(value, f.name), arrays, f"{where}.{f.name}")
                           for f in dataclasses.fields(value)}}
    if isinstance(value, tuple):
        return {"__tuple__": [encode(v, arrays, f"{where}[{i}]") for i, v in enumerate(value)]}
    if isinstance(value, list):
        return [encode(v, arrays, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, dict):
        if all(isinstance(k, str) and not k.startswith("__") for k in value):
            return {k: encode(v, arrays, f"{where}[{k!r}]") for k, v in value.items()}
        return {"__items__": [[encode(k, arrays, where), encode(v, arrays, f"{where}[{k!r}]")]
                              for k, v in value.items()]}
    raise CacheError(f"{where}: a {type(value).__name__} cannot be stored in a piece file "
                     "(numbers, text, lists, tuples, dicts, paths, enums, arrays and dataclasses can)")


def decode(tree, arrays):
    """The value :func:`encode` wrote (``arrays``: the NPZ file)."""
    if isinstance(tree, list):
        return [decode(v, arrays) for v in tree]
    if not isinstance(tree, dict):
        return tree
    if "__array__" in tree:
        return arrays[tree["__array__"]]
    if "__tuple__" in tree:
        return tuple(decode(v, arrays) for v in tree["__tuple__"])
    if "__path__" in tree:
        return Path(tree["__path__"])
    if "__enum__" in tree:
        return _resolve(tree["__enum__"])(decode(tree["value"], arrays))
    if "__items__" in tree:
        return {_hashable(decode(k, arrays)): decode(v, arrays) for k, v in tree["__items__"]}
    if "__dataclass__" in tree:
        cls = _resolve(tree["__dataclass__"])
        values = {k: decode(v, arrays) for k, v in tree["fields"].items()}
        init = {f.name for f in dataclasses.fields(cls) if f.init}
        obj = cls(**{k: v for k, v in values.items() if k in init})
        for k, v in values.items():
            if k not in init:
                object.__setattr__(obj, k, v)
        return obj
    return {k: decode(v, arrays) for k, v in tree.items()}


def _hashable(key):
    return tuple(_hashable(k) for k in key) if isinstance(key, list) else key


@dataclass
class Cache:
    """The pieces of one experiment under ``root`` (``DIR/<experiment>/cache/<piece>.npz``)."""

    root: Path
    hits: list[str] = field(default_factory=list)
    computed: list[str] = field(default_factory=list)

    def path(self, name: str) -> Path:
        return Path(self.root) / f"{name}.npz"

    def piece(self, name: str, key: str, compute: Callable, code: tuple[str, ...] = DEFAULT_CODE):
        """The stored value of piece ``name`` if its file was written under ``key`` and the current
        source of ``code``; else ``compute()``, written atomically."""
        full = hashlib.sha256(f"{key}|{source_digest(tuple(code))}".encode()).hexdigest()[:20]
        p = self.path(name)
        if p.is_file():
            try:
                with np.load(p) as f:  # no object arrays: nothing but numbers and text is read
                    head = json.loads(str(f["piece"]))
                    if head.get("format") == FORMAT and head.get("key") == full:
                        value = decode(head["value"], {k: f[k] for k in f.files if k != "piece"})
                        self.hits.append(name)
                        return value
            except (OSError, ValueError, KeyError, TypeError, AttributeError, ImportError):
                pass  # unreadable or written by other code: recompute
        value = compute()
        arrays: dict[str, np.ndarray] = {}
        head = {"format": FORMAT, "key": full, "inputs": key, "code": list(code),
                "value": encode(value, arrays, name)}
        Path(self.root).mkdir(parents=True, exist_ok=True)
        with atomic_path(p) as tmp:
            np.savez(tmp, piece=np.asarray(json.dumps(head)), **arrays)
        self.computed.append(name)
        return value
