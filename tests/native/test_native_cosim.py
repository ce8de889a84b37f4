"""The master co-simulates the solver FMU with the native estimator (``latentgust cosim
--estimator native``): the same loop, the Python-only start values left out, and a native FMU
built for another model refused by its card digest."""

import json

import numpy as np
import pytest

from latentgust_contract.case import CosimCase
from orchestration.errors import CosimError
from orchestration.master import run

from .conftest import SHIPPED, TINY

pytestmark = pytest.mark.slow  # builds the solver FMU (pythonfmu) and runs it: ≈ 1 min on 2 shared cores

H = json.loads((TINY / "card.json").read_text())["forecast"]["dt"]


@pytest.fixture(scope="module")
def units(tmp_path_factory):
    from orchestration.fmubuild.build import SOLVER, build_fmu
    from orchestration.fmubuild.native import build_native_fmu
    from orchestration.sensor_fmu.build import build_sensor_fmu

    out = tmp_path_factory.mktemp("units")
    build_sensor_fmu(out)  # the master reads Cp through the sensor FMU beside the solver's
    return {"solver": build_fmu(SOLVER, out), "native": build_native_fmu(TINY, out),
            "native_shipped": build_native_fmu(SHIPPED, tmp_path_factory.mktemp("shipped"))}


def test_master_runs_the_native_estimator(units):
    case = CosimCase(t_final=4 * H, start="rest", substeps=4, ensemble_size=20, field_every=10**6)
    res = run(units["solver"], units["native"], case, model_path=TINY)
    assert len(res.t) == 5 and np.all(np.isfinite(res.estimate["C_L_mean"]))
    assert np.all(res.estimate["C_L_std"][1:] > 0) and list(res.estimate["n_assimilated"][1:]) == [11] * 4
    # the health outputs are the unit's own, as for the Python estimator (no −1 "unknown")
    assert list(res.estimate["n_rejected"]) == [0] * 5 and set(res.estimate["ensemble_status"]) <= {0, 1}


def test_master_refuses_a_native_fmu_of_another_model(units):
    case = CosimCase(t_final=2 * H, start="rest", substeps=4, ensemble_size=20, field_every=10**6)
    with pytest.raises(CosimError, match="was built for the card"):
        run(units["solver"], units["native_shipped"], case, model_path=TINY)
    with pytest.raises(CosimError, match="pressure only"):
        run(units["solver"], units["native"], CosimCase(t_final=2 * H, start="rest", substeps=4, ensemble_size=20,
                                                        slices=1), model_path=TINY)


def test_the_native_runs_field_is_the_decoded_mean_latent_state(units):
    """The native unit writes no field: the master decodes its ξ̄ (xi_mean) as the Python unit does."""
    from orchestration.figures import mean_field_decoder

    case = CosimCase(t_final=4 * H, start="rest", substeps=4, ensemble_size=20, field_every=2)
    res = run(units["solver"], units["native"], case, model_path=TINY, decode=mean_field_decoder(TINY))
    assert res.est_fields.shape == res.true_fields.shape and res.est_fields.shape[0] == 3
    assert np.all(np.isfinite(res.est_fields)) and np.ptp(res.est_fields[-1]) > 0
