"""The PIV channel (fixture model): the estimator's PIV operator observes every crop node and drops
the nodes a reading leaves NaN, which is exactly the library EnKF on the explicitly masked operator;
the master's PIV sensor hides the body and its shadow at the true α; the estimator FMU reads the
field the master writes and assimilates it; bad combinations stop before any work."""

import json
from pathlib import Path

import numpy as np
import pytest

from latentgust_contract.errors import ContractError
from orchestration.errors import CosimError
from orchestration.master import CosimCase, PivSensor, run
from orchestration.recorder import McapRecorder

_CARD = json.loads((Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json").read_text())


def _mcap_grids(path, topic: str) -> list[np.ndarray]:
    """The foxglove.Grid messages of one topic, decoded to (rows, columns) float32 arrays."""
    import base64

    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as f:
        for _, _channel, message in make_reader(f).iter_messages(topics=[topic], log_time_order=True):
            g = json.loads(message.data)
            a = np.frombuffer(base64.b64decode(g["data"]), "<f4")
            out.append(a.reshape(-1, g["column_count"]))
    return out


def _summary():
    from latentgust_contract.card import CardSummary

    return CardSummary.from_card(_CARD)


def test_piv_with_nan_nodes_equals_the_masked_operator(model_path):
    """OnlineEstimator(piv) with NaN outside a shadow mask == library EnKF on masked_vorticity(mask)."""
    from estimator_fmu import HMM, EnKF, InitialEnsemble, Variant
    from estimator_fmu import observations as ob
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fastpath import latent_dynamics, pressure_observation
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator, vorticity_variances

    model = load_model(model_path)
    M, var_w = 30, 0.07
    settings = EstimatorSettings(ensemble_size=M, piv=True, noise_variance_vorticity=var_w, seed=4)
    est = OnlineEstimator(model, settings)
    sensor = PivSensor(_summary(), CosimCase(piv="shadow"), std=0.0)
    mask = sensor.mask(0.35)
    assert 0 < (~mask).sum() < mask.size  # the body and a shadow beneath it
    assert (~mask)[: mask.shape[0] // 2].sum() > (~mask)[mask.shape[0] // 2:].sum()  # beneath: low rows

    ny, nx = model.field_shape
    R_w = vorticity_variances(model, settings, range(nx)).reshape(ny, nx)[mask]
    obs = ob.concat(pressure_observation(model, variance=1e-4 + model.cp_model_error, dtype=np.float64, M_max=M),
                    ob.masked_vorticity(model.vorticity, mask, R_w, field_shape=model.field_shape))
    hmm = HMM(latent_dynamics(model, Q=model.Q, dtype=np.float64, M_max=M), obs,
              InitialEnsemble(model.xi_eq + 0.01, 1e-4), dt=model.forecast.dt)
    enkf, rng = EnKF(variant=Variant.AUTO, dtype=np.float64), np.random.default_rng(4)
    E = hmm.initial.sample(rng, M, np.float64)
    g = np.random.default_rng(5)
    for k in range(1, 4):
        cp = -0.5 + 0.3 * g.standard_normal(11)
        field = g.standard_normal((ny, nx)) * model.card["normalisation"]["vorticity"]["scale"]
        field[~mask] = np.nan
        est.step(cp, piv=field)
        y = np.concatenate([model.normalise("cp", cp), model.normalise("vorticity", field[mask])])
        E, info = enkf.cycle(E, y, hmm, k, rng)
        np.testing.assert_allclose(est.E, E, rtol=0, atol=1e-10)
        assert est.n_assimilated == info.d_used == 11 + int(mask.sum())


def test_piv_bad_input_is_refused(model_path):
    from estimator_fmu.artifact import load_model
    from estimator_fmu.errors import ShapeError
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator

    model = load_model(model_path)
    with pytest.raises(ContractError, match="piv"):
        EstimatorSettings(piv=True, slices=(0.5,))
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=10, piv=True))
    with pytest.raises(ShapeError, match="piv"):
        est.step(np.zeros(11), piv=np.zeros((3, 3)))
    bad = np.zeros(model.field_shape)
    bad[1, 1] = np.inf
    with pytest.raises(ShapeError, match="piv"):
        est.step(np.zeros(11), piv=bad)
    assert est.k == 0  # nothing stepped
    with pytest.raises(CosimError, match="slices"):
        CosimCase(piv="shadow", slices=1)
    with pytest.raises(CosimError, match="gauss-seidel"):
        CosimCase(piv="full", order="jacobi")
    with pytest.raises(CosimError, match="pressure"):
        CosimCase(pressure=False)
    with pytest.raises(CosimError, match="piv"):
        CosimCase(piv="stereo")


def test_cosim_with_piv_assimilates_the_measured_nodes(fmus, model_path, grid_params, tmp_path):
    """Live FMUs, 3 cycles: with the shadow the estimator assimilates the Cp and exactly the nodes
    the sensor measured; vorticity only, just the nodes."""
    base = dict(name="piv", K=1.0, Dy=0.3, sigma=0.12, y0=0.0, t0=0.15, start="rest", substeps=4,
                t_final=3 * _CARD["forecast"]["dt"], ensemble_size=20, field_every=1, slice_noise_variance=0.05,
                grid={"reynolds": _CARD["grid"]["reynolds"], "dx": _CARD["grid"]["dx"],
                      "domain": _CARD["grid"]["domain"], "crop": _CARD["grid"]["crop"], "wake": None})
    sensor = PivSensor(_summary(), CosimCase(piv="shadow"), std=0.0)
    for pressure in (True, False):
        res = run(fmus["solver"], fmus["estimator"], CosimCase(piv="shadow", pressure=pressure, **base),
                  model_path=model_path, recorder=McapRecorder(tmp_path / f"piv{pressure}.mcap"))
        measured = [int(sensor.mask(a).sum()) for a in res.truth["alpha"][1:]]
        assert res.estimate["n_assimilated"][1:].tolist() == [m + 11 * pressure for m in measured]
        # the recording holds the field each analysis assimilated: NaN exactly off the measured nodes
        piv = _mcap_grids(tmp_path / f"piv{pressure}.mcap", "/sensors/piv")
        assert len(piv) == 3
        for field, a in zip(piv, res.truth["alpha"][1:], strict=True):
            np.testing.assert_array_equal(np.isfinite(field), sensor.mask(a))
        assert np.isfinite(res.estimate["C_L_mean"]).all()
