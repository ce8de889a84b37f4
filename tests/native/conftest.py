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


def write_pod_model(folder: Path, modes: int = 6, seed: int = 0) -> Path:
    """A POD-family artifact (the shipped model's next family, ``training`` config ``cpu-v3``) made
    from the tiny fixture: its card with ``architecture.family = "pod"``, a POD encoder and decoder
    on a random orthonormal basis of ``modes`` modes, and the tiny model's own trained forecast MLP,
    loads head and f_inv, Q and ξ_eq (the parts the native estimator compiles)."""
    import copy
    import json

    import torch

    from estimator_fmu.artifact import TrainedModel, load_model, save_model
    from estimator_fmu.networks import NeuralODEStep, build_networks, check_architecture, set_pod_basis

    tiny = load_model(TINY)
    card = copy.deepcopy(json.loads((TINY / "card.json").read_text()))
    arch = check_architecture(dict(card["architecture"], family="pod", pod_modes=modes))
    card["architecture"] = arch
    nets = build_networks(arch, seed=seed)
    ny, nx = arch["field_shape"]
    g = torch.Generator().manual_seed(seed)
    V = torch.linalg.qr(torch.randn(ny * nx, modes, generator=g, dtype=torch.float64)).Q.T.float()
    set_pod_basis(nets["decoder"], torch.randn(ny * nx, generator=g), V, torch.linspace(2.0, 0.5, modes))
    for name in ("loads", "f_inv", "rhs"):
        nets[name].load_state_dict((tiny.forecast.rhs if name == "rhs" else getattr(tiny, name)).state_dict())
    step = NeuralODEStep(nets["rhs"], tiny.forecast.dt, tiny.forecast.method)
    model = TrainedModel(card=card, encoder=nets["encoder"], decoder=nets["decoder"], loads=nets["loads"],
                         f_inv=nets["f_inv"], forecast=step, Q=tiny.Q, xi_eq=tiny.xi_eq)
    return save_model(folder, model, card)


@pytest.fixture(scope="session")
def pod_model(tmp_path_factory) -> Path:
    """:func:`write_pod_model` in a temporary folder, once per session."""
    return write_pod_model(tmp_path_factory.mktemp("pod") / "model-tiny-pod")
