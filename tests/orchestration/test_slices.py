"""The vorticity-slice channel (fixture model, its 58-row crop): the estimator FMU with slice inputs
is the library EnKF on pressure + masked-vorticity observations (to 1e-12; a NaN node is dropped),
the solver FMU's slice outputs are its own vorticity at the columns ``slice_mask`` picks on the
card's crop, the master wires them through a seeded sensor model, and mismatched slices stop the
run with ``SliceMismatchError`` before stepping."""

import json
import math
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from orchestration.errors import CosimError, FMUCallError, SliceMismatchError
from orchestration.fmi import FMU
from orchestration.master import CP, CosimCase, run
from orchestration.slices import check_slices, slice_choice, variable_names

_CARD = json.loads((Path(__file__).resolve().parents[1] / "fixtures" / "model-tiny" / "card.json").read_text())
H = _CARD["forecast"]["dt"]
NY = len(_CARD["grid"]["y"])
PAPER_X = (-0.3, 0.5, 1.1)
VAR_W = 0.05  # not the default 1e-1: the parameter must reach the filter


def _columns(x, y, xs):
    """The crop column slice_mask marks for each x alone."""
    from estimator_fmu import observations as ob

    return [int(np.flatnonzero(ob.slice_mask(x, y, [xv]).any(axis=0))[0]) for xv in xs]


def _reference(model_path, xs, cps, slices, M, seed):
    """Library EnKF (public API) on y = [normalised Cp, normalised vorticity at the mask nodes]."""
    from estimator_fmu import HMM, EnKF, InitialEnsemble, Variant
    from estimator_fmu import observations as ob
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fastpath import DenseStack, latent_dynamics, pressure_observation
    from estimator_fmu.networks import LOADS_OUTPUTS

    model = load_model(model_path)
    mask = ob.slice_mask(model.crop_x, model.crop_y, xs)
    cols = sorted(_columns(model.crop_x, model.crop_y, xs))
    # Σ_y of the slice nodes: noise + the card's per-column decoder error (row by row, columns ascending)
    err = model.vorticity_model_error
    R_w = np.tile(VAR_W + (np.zeros(len(cols)) if err is None else err[cols]), len(model.crop_y))
    # the column operator (decodes the columns' receptive field; equal to masked_vorticity to float32
    # rounding: tests/estimator/test_columns.py)
    obs = ob.concat(pressure_observation(model, variance=1e-4 + model.cp_model_error, dtype=np.float64, M_max=M),
                    ob.column_vorticity(model.vorticity, cols, R_w, field_shape=model.field_shape))
    hmm = HMM(latent_dynamics(model, Q=model.Q, dtype=np.float64, M_max=M), obs,
              InitialEnsemble(model.xi_eq + 0.01, 1e-4), dt=model.forecast.dt)
    enkf = EnKF(variant=Variant.AUTO, dtype=np.float64)
    rng = np.random.default_rng(seed)
    E = hmm.initial.sample(rng, M, np.float64)
    loads = DenseStack(model.loads, np.float64, M)
    cols = _columns(model.crop_x, model.crop_y, xs)
    out, used = [], []
    for k, (cp, sl) in enumerate(zip(cps, slices, strict=True), start=1):
        field = np.full(mask.shape, np.nan)
        field[:, cols] = sl.T
        y = np.concatenate([model.normalise("cp", cp), model.normalise("vorticity", field[mask])])
        E, info = enkf.cycle(E, y, hmm, k, rng)
        L = loads(E)
        cl = model.denormalise("cl", L[:, LOADS_OUTPUTS["CL"]][:, 0])
        cpe = model.denormalise("cp", L[:, LOADS_OUTPUTS["cp"]])
        out.append(np.concatenate([[cl.mean(), cl.std(ddof=1)], cpe.mean(0), E.mean(0)]))
        used.append((info.d_used, info.variant))
    return np.array(out), used, model.n


def _names(n):
    return (["C_L_mean", "C_L_std"] + [f"Cp_mean[{i}]" for i in range(1, 12)]
            + [f"xi_mean[{i}]" for i in range(1, n + 1)])


@pytest.mark.parametrize(("xs", "M", "variant"), [((-0.3,), 100, "senkf"), (PAPER_X, 40, "es_enkf")])
def test_estimator_fmu_with_slices_equals_library_enkf(fmus, model_path, xs, M, variant):
    rng = np.random.default_rng(3)
    cycles, k = 6, len(xs)
    cps = -0.5 + 0.3 * rng.standard_normal((cycles, 11))
    slices = rng.standard_normal((cycles, k, NY))
    slices[2, 0, [4, 40]] = math.nan  # two missing nodes: dropped
    slices[4] = math.nan  # no slice reading at all in one cycle
    ref, used, n = _reference(model_path, xs, cps, slices, M, seed=9)
    d = 11 + k * NY
    assert [u[0] for u in used] == [d, d, d - 2, d, 11, d]
    assert used[0][1].value == variant  # auto: sEnKF for d ≤ M, ES-EnKF for d > M
    rows, n_used = [], []
    with FMU(fmus["estimator"], "e") as e:
        e.initialize({"model_path": str(model_path), "ensemble_size": M, "seed": 9, "slices": json.dumps(list(xs)),
                      "noise_variance_vorticity": VAR_W})
        assert e.integer(["n_slices"]) == [k]
        node_x = e.real([f"slice_node_x[{j}]" for j in range(1, k + 1)])
        np.testing.assert_array_equal(node_x, np.asarray(_CARD["grid"]["x"])[_columns(_CARD["grid"]["x"],
                                                                                      _CARD["grid"]["y"], xs)])
        for c in range(cycles):
            e.set(dict(zip(CP, cps[c], strict=True)))
            e.set(dict(zip(variable_names(range(1, k + 1), NY), slices[c].ravel(), strict=True)))
            e.do_step(c * H, H)
            rows.append(e.real(_names(n)))
            n_used.append(e.integer(["n_assimilated"])[0])
    np.testing.assert_allclose(np.array(rows), ref, rtol=0, atol=1e-12)
    assert n_used == [u[0] for u in used]


def test_estimator_slice_parameter_and_input_errors(fmus, model_path):
    def fails(params, match, step=None):
        with FMU(fmus["estimator"], "e") as e, pytest.raises(FMUCallError) as info:
            e.initialize({"model_path": str(model_path), "ensemble_size": 20, **params})
            if step:
                e.set(step)
                e.do_step(0.0, H)
        assert info.value.status == 3 and any(match in m for m in info.value.messages), info.value.messages

    fails({"slices": "[5.0]"}, "vorticity slice x: got 5.0")  # outside the card's crop
    fails({"slices": "[-0.3, 0.5, 1.1, 1.5]"}, "at most 3")
    fails({"slices": "[-0.3, -0.31]"}, "distinct crop columns")  # both the column at x = -0.304
    fails({"slices": "[-0.3]", "noise_variance_vorticity": 0.0}, "noise_variance_vorticity")
    fails({"slices": "[-0.3]"}, "input omega_slice[1,7] = inf", step={"omega_slice[1,7]": math.inf})


def test_solver_slice_outputs_are_its_vorticity_at_the_estimator_columns(fmus, grid_params, tmp_path):
    crop = tmp_path / "crop.npy"
    names = variable_names(range(1, 4), 120)
    with FMU(fmus["solver"], "s") as s:
        s.initialize({**grid_params, "slices_enabled": True, "crop_file": str(crop)})
        x, y = _CARD["grid"]["x"], _CARD["grid"]["y"]
        cols = _columns(x, y, PAPER_X)
        np.testing.assert_array_equal(s.real([f"slice_x[{j}]" for j in (1, 2, 3)]), PAPER_X)
        np.testing.assert_allclose(s.real([f"slice_node_x[{j}]" for j in (1, 2, 3)]), np.asarray(x)[cols],
                                   rtol=0, atol=1e-12)
        for k in range(3):
            if k:
                s.do_step((k - 1) * H, H)
            out = s.real(names).reshape(3, 120)
            field = np.load(crop)  # the solver's own crop (ny, nx), float32, written by the same step
            assert np.isnan(out[:, NY:]).all()  # rows beyond crop_ny
            np.testing.assert_array_equal(out[:, :NY].astype(np.float32), field[:, cols].T)
        assert np.abs(out[:, :NY]).max() > 1e-3  # the flow has vorticity there: the comparison sees it
    with FMU(fmus["solver"], "s") as s:
        s.initialize(grid_params)  # slices_enabled defaults to false: outputs NaN, no columns
        s.do_step(0.0, H)
        assert np.isnan(s.real(names)).all() and np.isnan(s.real(["slice_node_x[1]"])).all()


def _case(**kw):
    base = dict(t_final=3 * H, start="rest", substeps=4, ensemble_size=30, field_every=3)
    return CosimCase(**{**base, **kw})


def test_master_wires_slices_through_their_sensor_model(fmus, model_path, tmp_path):
    from estimator_fmu.artifact import load_model
    from estimator_fmu.fmu.session import EstimatorSettings, OnlineEstimator
    from orchestration.figures import to_dataset
    from orchestration.recorder import McapRecorder

    xs = (0.5, -0.3)  # estimator slice 1 is the solver's slice 2: the wiring maps by x
    res = run(fmus["solver"], fmus["estimator"], _case(), model_path=model_path, slices=xs,
              recorder=McapRecorder(tmp_path / "run.mcap"))
    assert res.slice_x == xs and res.slice_truth.shape == res.slice_readings.shape == (4, 2, NY)
    cols = _columns(_CARD["grid"]["x"], _CARD["grid"]["y"], xs)
    steps = np.round(res.fields_t / H).astype(int)
    assert list(steps) == [0, 3]
    for s, k in enumerate(steps):  # slice j carries the solver's vorticity at x = xs[j] (its crop snapshot)
        np.testing.assert_array_equal(res.slice_truth[k].astype(np.float32), res.true_fields[s][:, cols].T)
    noise = res.slice_readings[1:] - res.slice_truth[1:]
    sigma = math.sqrt(1e-1) * _CARD["normalisation"]["vorticity"]["scale"]
    assert abs(noise.std() / sigma - 1) < 0.15 and np.isnan(res.slice_readings[0]).all()
    est = OnlineEstimator(load_model(model_path), EstimatorSettings(ensemble_size=30, slices=xs))
    c_l = []
    for cp, sl in zip(res.readings[1:], res.slice_readings[1:], strict=True):
        est.step(cp, sl)
        c_l.append(est.summary()["C_L"][0])
    np.testing.assert_allclose(res.estimate["C_L_mean"][1:], c_l, rtol=0, atol=1e-12)
    # the recording and the NetCDF summary carry the slices as the run saw them
    msgs = _mcap_messages(tmp_path / "run.mcap")
    truth, readings = msgs["/truth/slices"], msgs["/sensors/slices"]
    assert len(truth) == 4 and len(readings) == 3 and truth[0]["x"] == list(xs) and len(truth[0]["y"]) == NY
    np.testing.assert_array_equal(np.array([m["values"] for m in truth], float), res.slice_truth)
    np.testing.assert_array_equal(np.array([m["values"] for m in readings], float), res.slice_readings[1:])
    assert [m["n_assimilated"] for m in msgs["/estimate/health"]][1:] == [11 + 2 * NY] * 3
    ds = to_dataset(res)
    np.testing.assert_array_equal(ds["reading_slice_vorticity"].values, res.slice_readings)
    assert ds["slice_x"].values.tolist() == list(xs) and ds["true_slice_vorticity"].attrs["units"] == "U/c"
    plain = run(fmus["solver"], fmus["estimator"], _case(), model_path=model_path)
    np.testing.assert_array_equal(plain.readings, res.readings)  # the Cp noise stream is unchanged
    assert np.abs(plain.estimate["C_L_mean"][1:] - res.estimate["C_L_mean"][1:]).max() > 1e-9


def _mcap_messages(path) -> dict[str, list[dict]]:
    """Every JSON message of a recording, by topic, in log-time order."""
    from mcap.reader import make_reader

    out: dict[str, list[dict]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(json.loads(message.data))
    return out


class _View:
    def __init__(self, reals: dict, ints: dict | None = None):
        self.r, self.i = reals, ints or {}
        self.vars = reals

    def real(self, names):
        return np.array([self.r[n] for n in names], float)

    def integer(self, names):
        return [self.i[n] for n in names]


def _solver_view(node_x=(-0.304, 0.488, 1.088)):
    return _View({**{f"slice_x[{j}]": v for j, v in enumerate(PAPER_X, 1)},
                  **{f"slice_node_x[{j}]": v for j, v in enumerate(node_x, 1)}})


def _estimator_view(xs, node_x):
    return _View({**{f"slice_x[{j}]": v for j, v in enumerate(xs, 1)},
                  **{f"slice_node_x[{j}]": v for j, v in enumerate(node_x, 1)}}, {"n_slices": len(xs)})


def test_mismatched_slices_raise_the_named_error(fmus, model_path):
    assert check_slices(_solver_view(), _estimator_view((1.1, -0.3), (1.088, -0.304))) == [3, 1]
    with pytest.raises(SliceMismatchError) as info:
        check_slices(_solver_view(), _estimator_view((0.7, 0.5, 1.1), (0.704, 0.512, 1.088)))
    msg = str(info.value)
    assert len(info.value.mismatches) == 2  # slice 1.1 matches: not listed
    assert "x = 0.7 is not a solver slice" in msg and "x = 0.5: the solver reads the crop column at x = 0.488" in msg
    with pytest.raises(SliceMismatchError, match="slices_enabled is false"):
        check_slices(_solver_view((math.nan,) * 3), _estimator_view((-0.3,), (-0.304,)))
    with pytest.raises(SliceMismatchError, match="is not a solver slice"):  # through the master, before stepping
        run(fmus["solver"], fmus["estimator"], _case(), model_path=model_path, slices=(0.7,))
    with pytest.raises(SliceMismatchError, match="slices_enabled is false"):
        run(fmus["solver"], fmus["estimator"], _case(solver_parameters={"slices_enabled": False}),
            model_path=model_path, slices=1)


def test_slice_choice_and_declared_variables(fmus):
    assert [slice_choice(v) for v in ("none", "1", "3", 0, 3, [0.5])] == [0, 1, 3, 0, 3, (0.5,)]
    for bad in ("4", 4, True, (0.5, 0.5), (1.0, 2.0, 3.0, 4.0), (math.nan,)):
        with pytest.raises(CosimError, match="slices"):
            slice_choice(bad)
    assert CosimCase(slices="3").slices == 3
    for which, causality in (("solver", "output"), ("estimator", "input")):
        with zipfile.ZipFile(fmus[which]) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
        sl = [v for v in root.find("ModelVariables") if v.get("name").startswith("omega_slice[")]
        assert [v.get("name") for v in sl] == variable_names((1, 2, 3), 120)
        assert {(v.get("causality"), v.find("Real").get("unit"), v.find("Real").get("start")) for v in sl} == {
            (causality, "U_inf/c", "NaN")}
