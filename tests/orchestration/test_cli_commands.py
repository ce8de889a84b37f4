"""The CLI's subcommands are always there: a stage that cannot be imported is an error that
names it, never a command that silently vanishes (issue 29)."""

from __future__ import annotations

import sys

import pytest

from orchestration.cli import make_parser

COMMANDS = ("simulate", "dataset", "train", "cosim", "replay")


def _commands(parser) -> set[str]:
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return set(sub.choices)


def test_every_stage_registers_its_command():
    assert set(COMMANDS) <= _commands(make_parser())


@pytest.mark.parametrize("module", ["training.dataset.cli", "training.train.cli"])
def test_a_stage_that_fails_to_import_is_an_error_not_a_missing_command(monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # import of it raises ImportError
    with pytest.raises(ImportError, match=module):
        make_parser()
