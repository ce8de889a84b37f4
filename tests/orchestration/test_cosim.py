"""A short co-simulated window with the fixture model: the fmpy master (Gauss–Seidel), its MCAP
recording read back, the same pair under libcosim (Jacobi: the one-step lag), each FMU alone
under fmpy.simulate_fmu with an input file, the card check, and `cosim` without a model."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from orchestration.errors import ModelCardMismatchError
from orchestration.master import CP, EST, CosimCase, check_against_card, run, solver_parameters
from orchestration.recorder import TOPICS, McapRecorder
from solver_fmu.config import wake_fields

STEPS = 4
#: the fixture model's forecast step = the communication step
_CARD = Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json"
H = json.loads(_CARD.read_text())["forecast"]["dt"]


def _case(**kw):
    base = dict(t_final=STEPS * H, start="rest", substeps=4, ensemble_size=30, field_every=2, sensor_noise=False)
    return CosimCase(**{**base, **kw})


@pytest.fixture(scope="module")
def gs_run(fmus, model_path, tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    res = run(fmus["solver"], fmus["estimator"], _case(), model_path=model_path, recorder=McapRecorder(path))
    return res, path


def _library_estimates(model_path, readings, M=30, seed=0):
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator

    est = OnlineEstimator(load_model(model_path), EstimatorSettings(ensemble_size=M, seed=seed))
    out = []
    for y in readings:
        est.step(y)
        out.append(est.summary()["C_L"][0])
    return np.array(out)


def test_gauss_seidel_estimate_uses_the_same_step_reading(gs_run, model_path):
    res, _ = gs_run
    assert np.allclose(res.t, H * np.arange(STEPS + 1), atol=1e-12)
    assert np.isfinite(res.truth["Cp"]).all() and np.isfinite(res.estimate["C_L_mean"]).all()
    # sensor noise off: the reading of step k is the solver's Cp(t_k)
    np.testing.assert_array_equal(res.readings[1:], res.truth["Cp"][1:])
    same = _library_estimates(model_path, res.truth["Cp"][1:])
    lagged = _library_estimates(model_path, np.vstack([np.full(11, np.nan), res.truth["Cp"][1:-1]]))
    np.testing.assert_allclose(res.estimate["C_L_mean"][1:], same, rtol=0, atol=1e-12)
    assert np.abs(res.estimate["C_L_mean"][1:] - lagged).max() > 1e-6
    assert res.true_fields.shape == res.est_fields.shape == (3, 58, 133) and np.isfinite(res.est_fields).all()


def test_mcap_read_back(gs_run):
    from mcap.reader import make_reader

    res, path = gs_run
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        schemas = {s.id: s for s in summary.schemas.values()}
        assert set(channels) == set(TOPICS)
        for topic, ch in channels.items():
            assert schemas[ch.schema_id].name == TOPICS[topic] and schemas[ch.schema_id].encoding == "jsonschema"
            assert ch.message_encoding == "json"
        counts = {channels_by_id.topic: n for channels_by_id, n in
                  ((summary.channels[cid], n) for cid, n in summary.statistics.channel_message_counts.items())}
        assert counts == {"/truth/loads": STEPS + 1, "/truth/cp": STEPS + 1, "/sensors/cp": STEPS,
                          "/estimate/loads": STEPS + 1, "/estimate/cp": STEPS + 1, "/estimate/health": STEPS + 1,
                          "/truth/vorticity": 3, "/estimate/vorticity": 3}
        f.seek(0)
        times, loads = [], []
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            times.append(message.log_time)
            if channel.topic == "/estimate/loads":
                loads.append(json.loads(message.data))
        assert all(b >= a for a, b in zip(times, times[1:], strict=False))
        assert [round(d["t"] * 1e9) for d in loads] == [round(t * 1e9) for t in res.t]
        np.testing.assert_allclose([d["C_L"]["mean"] for d in loads], res.estimate["C_L_mean"], rtol=1e-15)
        f.seek(0)
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert meta["latentgust"]["card_digest"] == res.card_digest
    assert json.loads(meta["latentgust"]["case"])["K"] == 1.125


def test_libcosim_pair_is_jacobi_with_a_one_step_lag(fmus, model_path, gs_run, grid_params):
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    from orchestration.libcosim_master import run_pair

    log_output_level(CosimLogLevel.ERROR)
    res, _ = gs_run
    jac = run(fmus["solver"], fmus["estimator"], _case(order="jacobi"), model_path=model_path)
    sp = solver_parameters(_case(), res.card, H, "")  # the run's card summary: the fixture's grid
    ep = {"model_path": str(model_path), "ensemble_size": 30}
    lc = run_pair(fmus["solver"], fmus["estimator"], sp, ep, H, STEPS, {"solver": CP + ["C_L"], "estimator": EST})
    np.testing.assert_allclose(lc["solver"][:, :11], res.truth["Cp"][1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(lc["solver"][:, 11], res.truth["C_L"][1:], rtol=0, atol=1e-12)
    jac_est = np.column_stack([jac.estimate[q][1:] for q in EST])
    gs_est = np.column_stack([res.estimate[q][1:] for q in EST])
    np.testing.assert_allclose(lc["estimator"], jac_est, rtol=0, atol=1e-12)
    assert np.abs(lc["estimator"] - gs_est).max() > 1e-6  # the lag is visible


def test_each_fmu_alone_under_fmpy_simulate_with_an_input_file(fmus, model_path, grid_params, tmp_path):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv

    n = 3
    t = H * np.arange(n + 1)
    (tmp_path / "cp.csv").write_text("time," + ",".join(f'"{c}"' for c in CP) + "\n" + "".join(
        f"{ti}," + ",".join(f"{-0.5 + 0.1 * np.sin(i + ti):.6f}" for i in range(11)) + "\n" for ti in t))
    r = simulate_fmu(str(fmus["estimator"]), start_values={"model_path": str(model_path), "ensemble_size": 20},
                     input=read_csv(str(tmp_path / "cp.csv")), stop_time=n * H, step_size=H, output_interval=H,
                     output=["C_L_mean", "cycle"])
    assert list(r["cycle"]) == list(range(n + 1)) and np.isfinite(r["C_L_mean"]).all()
    (tmp_path / "alpha.csv").write_text("time,alpha_in\n" + "".join(f"{ti},{0.2 * ti}\n" for ti in t))
    r = simulate_fmu(str(fmus["solver"]), start_values={**grid_params, "motion": "external", "gust": False},
                     input=read_csv(str(tmp_path / "alpha.csv")), stop_time=n * H, step_size=H,
                     output_interval=H, output=["alpha", "alpha_dot", "C_L"])
    # an input set before doStep(t_k) is reached at t_{k+1}: α(t_k) = 0.2·t_{k-1}…  linear in between
    np.testing.assert_allclose(r["alpha"][1:], 0.2 * t[:-1], rtol=0, atol=1e-12)
    assert np.isfinite(r["C_L"]).all()


class _StubSolver:
    def __init__(self, **over):
        self.v = {"reynolds": 100.0, "dx": 0.024, **{f"crop[{i}]": c for i, c in
                                                     enumerate((-1.0, 2.2, -0.7, 0.7), start=1)},
                  **{f"sensor_fraction[{i}]": (i - 0.5) / 11 for i in range(1, 12)}, "crop_ny": 58, "crop_nx": 133,
                  "wake": "drop"}  # the fixture's data: the tiny preset drops vorticity at the edge
        self.v.update(over)

    def string(self, name):
        assert name == "wake_config"
        return json.dumps(wake_fields(self.v["wake"]))

    def real(self, names):
        return np.array([self.v[n] for n in names])

    def integer(self, names):
        return [self.v[n] for n in names]


def test_card_check_names_every_mismatch(model_path):
    from estimator_fmu.artifact import read_card
    from latentgust_contract.card import CardSummary

    card = CardSummary.from_card(read_card(model_path))
    check_against_card(_StubSolver(), card)  # the fixture's grid: passes
    with pytest.raises(ModelCardMismatchError) as info:
        check_against_card(_StubSolver(reynolds=200.0, **{"sensor_fraction[3]": 0.3}, crop_nx=132), card)
    msg = str(info.value)
    assert "reynolds" in msg and "sensor_fraction" in msg and "crop shape" in msg and "dx" not in msg
    assert "wake" not in msg
    with pytest.raises(ModelCardMismatchError, match="wake: solver"):  # a buffer run against dropped data
        check_against_card(_StubSolver(wake="buffer"), card)
    assert card.wake is None and solver_parameters(CosimCase(), card, 0.024, "")["wake"] == "drop"
    buffered = dataclasses.replace(card, wake=wake_fields("buffer"))
    check_against_card(_StubSolver(wake="buffer"), buffered)
    assert wake_fields(solver_parameters(CosimCase(), buffered, 0.024, "")["wake"]) == buffered.wake


def test_cosim_without_a_model_stops_with_a_clear_message(tmp_path, capsys):
    from orchestration.cli import main

    code = main(["cosim", "--model", str(tmp_path / "models" / "latentgust-cpu-v2"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and "no trained model" in err and "No stand-in" in err
    assert not list(tmp_path.glob("r.*"))


def test_case_validation():
    with pytest.raises(Exception, match="order"):
        CosimCase(order="parallel")
    assert math.isclose(CosimCase().K, 1.125)


def test_posterior_vorticity_std_is_the_member_spread(fmus, model_path):
    """field_std: the estimator FMU writes the ensemble std of the decoded vorticity; it equals
    the std over members decoded one by one by the library (same readings, same seed)."""
    import torch

    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator

    res = run(fmus["solver"], fmus["estimator"], _case(field_std=True), model_path=model_path)
    assert res.std_fields.shape == res.est_fields.shape == (3, 58, 133)
    model = load_model(model_path)
    est = OnlineEstimator(model, EstimatorSettings(ensemble_size=30))
    for y in res.readings[1:3]:
        est.step(y)
    with torch.no_grad():
        members = np.stack([model.denormalise("vorticity", model.decoder(torch.as_tensor(e[None], dtype=torch.float32))
                                              [0, 0].numpy().astype(np.float64)) for e in est.E])
    np.testing.assert_allclose(res.std_fields[1], members.std(axis=0, ddof=1), rtol=1e-5, atol=1e-6)
    assert res.std_fields[1].max() > 0
    assert run(fmus["solver"], fmus["estimator"], _case(), model_path=model_path).std_fields is None
