"""Make the repository root importable when the package is not installed (``pip install -e``)."""

import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

import pytest  # noqa: E402

from latentgust_contract.card import SHIPPED_MODEL  # noqa: E402

ROOT = Path(_ROOT)
TINY = ROOT / "tests" / "fixtures" / "model-tiny"
SHIPPED = ROOT / SHIPPED_MODEL


@pytest.fixture(scope="session")
def core_for(tmp_path_factory):
    """The C core library (ctypes) of a model folder, compiled once per folder and session."""
    from estimator_fmu.native.codegen import compile_library
    from estimator_fmu.native.lib import Core

    cache = {}

    def get(folder: Path) -> Core:
        if folder not in cache:
            cache[folder] = Core(compile_library(folder, tmp_path_factory.mktemp("lgn"), fmi=False))
        return cache[folder]

    return get
