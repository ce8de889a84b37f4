"""Every expected failure names the exception it expects (issue 29): an xfail without
``raises=`` would read a crash (an ImportError, a BlowUpError, a typo) as the known defect."""

from __future__ import annotations

import ast
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def xfails_without_raises(source: str) -> list[int]:
    """Line numbers of the ``xfail(...)`` calls (marks and ``pytest.xfail``) without ``raises=``."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name == "xfail" and not any(k.arg == "raises" for k in node.keywords):
                lines.append(node.lineno)
    return lines


def test_every_xfail_names_the_exception_it_expects():
    missing = [f"{p.relative_to(TESTS)}:{n}" for p in sorted(TESTS.rglob("*.py"))
               for n in xfails_without_raises(p.read_text())]
    assert not missing, f"xfail without raises= at {missing}"


def test_the_scan_sees_a_mark_without_raises():
    bad = "import pytest\n\n@pytest.mark.xfail(strict=True, reason='x')\ndef test_a():\n    pass\n"
    good = bad.replace("strict=True", "raises=AssertionError, strict=True")
    assert xfails_without_raises(bad) == [3] and xfails_without_raises(good) == []
