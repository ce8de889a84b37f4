"""The JSON round trip shared by the contract's dataclasses (settings, case): tuples as lists,
keys sorted, ``from_dict`` the constructor (a subclass may check the keys first)."""

from __future__ import annotations

import json
from dataclasses import asdict


class JsonRecord:
    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict):
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str):
        return cls.from_dict(json.loads(text))
