"""The native sensor FMU (LatentGustSensor, orchestration/sensor_fmu/): its Philox4x32-10 against
the published known answers, every reading equal to a NumPy transcription of the stated draw
(counter layout, Box–Muller, dropout word), the readings equal to the master's Python sensor
model (orchestration/sensors.py) in distribution (KS over 10⁵ draws per channel), the model
description generated from the same table as the C header, and the FMI refusals."""

import ctypes
import math
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from scipy import stats

from orchestration.errors import FMUCallError
from orchestration.fmi import FMU
from orchestration.sensor_fmu.build import IDENT, VARIABLES, build_sensor_fmu, model_header
from orchestration.sensor_fmu.reference import philox4x32_10, readings
from orchestration.sensors import SensorModel

N = 11
CP_TRUE = [f"Cp_true[{i}]" for i in range(1, N + 1)]
CP = [f"Cp[{i}]" for i in range(1, N + 1)]
STD = np.linspace(0.05, 0.6, N)  # a card's cp_std (physical)
TRUTH = np.linspace(-1.2, 0.9, N)


@pytest.fixture(scope="module")
def sensor(fmus):
    return fmus["sensor"]


KAT = [  # Random123 kat_vectors: counter, key → output
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@pytest.mark.parametrize("ctr,key,want", KAT)
def test_philox_transcription_known_answers(ctr, key, want):
    assert philox4x32_10(np.array(ctr, np.uint64), np.array(key, np.uint64)).tolist() == list(want)


def _unit(path, params: dict, name="s") -> FMU:
    u = FMU(path, name)
    u.initialize(params)
    return u


def _params(noise_variance=1e-4, bias=0.0, dropout=0.0, seed=1, std=STD):
    return {"noise_variance": noise_variance, "bias": bias, "dropout": dropout, "seed": seed,
            **{f"cp_std[{i}]": float(s) for i, s in enumerate(std, 1)}}


def test_readings_equal_the_stated_draw(sensor):
    par = dict(noise_variance=2e-3, bias=0.03, dropout=0.25, seed=12345)
    truth = np.sin(np.arange(40)[:, None] + np.arange(N))  # a new truth every step
    truth[5, 3] = math.nan  # a missing input stays missing
    with _unit(sensor, _params(**par)) as u:
        assert np.isnan(u.real(CP)).all()  # no reading before the first step
        got = []
        for k, row in enumerate(truth):
            u.set(dict(zip(CP_TRUE, row, strict=True)))
            u.do_step(k * 0.024, 0.024)
            got.append(u.real(CP))
    want = readings(truth, STD, **par)
    want[5, 3] = math.nan
    np.testing.assert_allclose(np.array(got), want, rtol=1e-14, atol=1e-15)
    assert 0 < np.isnan(want).sum() < want.size


def _fmu_draws(path, params, steps):
    """``steps`` readings of the constant truth TRUTH, through the binary's FMI functions (ctypes,
    no per-call Python checks: 10⁵ steps in ≈ 1 s); every status checked."""
    u = _unit(path, params)
    try:
        lib, comp = u.fmu.dll, u.fmu.component
        vr = (ctypes.c_uint * N)(*u.vr(CP))
        u.set(dict(zip(CP_TRUE, TRUTH, strict=True)))
        buf, out = (ctypes.c_double * N)(), np.empty((steps, N))
        step, get = lib.fmi2DoStep, lib.fmi2GetReal
        step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
        get.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
        bad = 0
        for k in range(steps):
            bad |= step(comp, k * 0.5, 0.5, 1) | get(comp, vr, N, buf)
            out[k] = buf
        assert bad == 0, u.messages
        return out
    finally:
        u.close()


def test_readings_equal_the_python_sensor_model_in_distribution(sensor):
    """KS over 10⁵ draws per channel: FMU vs SensorModel with the same σ_i, bias; the dropout
    share of both within 5 binomial standard errors of the probability."""
    n, var, bias, p = 100_000, 4e-2, 0.02, 0.1
    fmu = _fmu_draws(sensor, _params(noise_variance=var, bias=bias, dropout=p, seed=3), n)
    model = SensorModel(noise_std=tuple(math.sqrt(var) * STD), bias=bias, dropout=p, seed=3)
    rng = model.generator()
    py = np.array([model.read(TRUTH, rng) for _ in range(n)])
    se = math.sqrt(p * (1 - p) / n)
    for i in range(N):
        a, b = fmu[:, i], py[:, i]
        assert abs(np.isnan(a).mean() - p) < 5 * se and abs(np.isnan(b).mean() - p) < 5 * se, i
        res = stats.ks_2samp(a[~np.isnan(a)], b[~np.isnan(b)])
        assert res.pvalue > 1e-3, (i, res)
        # and against the exact law, which a common error of both would not pass
        assert stats.kstest(a[~np.isnan(a)], "norm", args=(TRUTH[i] + bias, math.sqrt(var) * STD[i])).pvalue > 1e-3


def test_description_and_header_come_from_one_table(sensor, tmp_path):
    assert validate_fmu(str(sensor)) == []
    md = read_model_description(str(sensor))
    assert [(v.name, v.valueReference, v.causality) for v in md.modelVariables] == \
        [(v.name, i, v.causality) for i, v in enumerate(VARIABLES)]
    with zipfile.ZipFile(sensor) as z:
        header = z.read("sources/model.h").decode()
        modes = {i.filename: (i.external_attr >> 16) & 0o777 for i in z.infolist()}
        root = ET.fromstring(z.read("modelDescription.xml"))
    assert header == model_header(md.guid)
    assert modes[f"binaries/linux64/{IDENT}.so"] == 0o755 and modes["modelDescription.xml"] == 0o644
    assert root.find("DefaultExperiment").get("stepSize") == "0.024"
    assert all(math.isnan(float(v.start)) for v in md.modelVariables if v.causality == "input")
    again = build_sensor_fmu(tmp_path)  # reproducible: same sources → same archive
    assert again.read_bytes() == sensor.read_bytes()


def _fails(fn, *args, match):
    with pytest.raises(FMUCallError) as info:
        fn(*args)
    assert info.value.status == 3 and any(match in m for m in info.value.messages), info.value.messages


def test_refusals_name_the_call_and_the_value(sensor):
    with FMU(sensor, "s") as u:
        _fails(u.do_step, 0.0, 0.024, match="fmi2DoStep in state 'instantiated'")
    for bad, match in (({"dropout": 1.0}, "dropout = 1"), ({"noise_variance": -1.0}, "noise_variance = -1"),
                       ({"seed": -2}, "seed = -2"), ({"cp_std[4]": math.inf}, "cp_std[4] = inf")):
        with FMU(sensor, "s") as u:
            _fails(u.initialize, {**_params(), **bad}, match=match)
    with _unit(sensor, _params()) as u:
        _fails(u.set, {"bias": 1.0}, match="is fixed after initialisation")
        _fails(u.do_step, 0.5, 0.024, match="fmi2DoStep at t = 0.5, but the unit is at t = 0")
        _fails(u.do_step, 0.0, -0.024, match="communicationStepSize = -0.024")
        u.set({"Cp_true[3]": math.inf})
        _fails(u.do_step, 0.0, 0.024, match="input Cp_true[3] = inf")
        u.set({"Cp_true[3]": 0.0})
        u.do_step(0.0, 0.024)  # still usable
        first = u.real(CP)
        u.call("reset")
        u.initialize(_params())
        u.set({"Cp_true[3]": 0.0})
        u.do_step(0.0, 0.024)
        np.testing.assert_array_equal(u.real(CP), first)


def test_the_master_reads_the_cp_through_the_sensor_fmu(fmus, model_path, tmp_path):
    """By default the master's Cp readings are the sensor FMU's: the NumPy draw of the truth the
    solver FMU gave at each step; ``sensor_fmu='python'`` is the Python model; a missing unit is a
    named error before any FMU loads."""
    import dataclasses
    import shutil

    from orchestration.errors import CosimError
    from orchestration.master import CosimCase, run

    h = 0.023999999999999997
    case = CosimCase(t_final=3 * h, start="rest", substeps=4, ensemble_size=20, dropout=0.3, sensor_bias=0.01,
                     noise_variance=1e-3, sensor_seed=5)
    res = run(fmus["solver"], fmus["estimator"], case, model_path=model_path)
    want = readings(res.truth["Cp"][1:], res.card.cp_std, 1e-3, 0.01, 0.3, seed=5)
    np.testing.assert_allclose(res.readings[1:], want, rtol=1e-14, atol=1e-15)
    assert np.isnan(res.readings[0]).all()
    py = run(fmus["solver"], fmus["estimator"], case, model_path=model_path, sensor_fmu="python")
    model = SensorModel(noise_std=tuple(math.sqrt(1e-3) * np.asarray(res.card.cp_std)), bias=0.01, dropout=0.3, seed=5)
    rng = model.generator()
    np.testing.assert_array_equal(py.readings[1:], np.array([model.read(cp, rng) for cp in py.truth["Cp"][1:]]))
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(fmus["solver"], lone)
    with pytest.raises(CosimError, match="LatentGustSensor.fmu not found"):
        run(lone / fmus["solver"].name, fmus["estimator"], dataclasses.replace(case), model_path=model_path)
