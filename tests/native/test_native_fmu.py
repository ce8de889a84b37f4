"""LatentGustEstimatorC.fmu: a valid FMI 2.0 co-simulation unit that links only libc/libm,
runs in a C host under ``env -i`` with no libpython mapped, in fmpy, libcosim and ecospy, and
gives the C session's outputs; the state table rejects calls in the wrong state."""

import json
import os
import re
import resource
import shutil
import subprocess
import time
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from estimator_fmu.native.variables import variables
from latentgust_contract.signals import ESTIMATOR_BY_NAME, default
from orchestration.fmi import FMU, FMUCallError

from .conftest import ROOT, TINY

ID = "LatentGustEstimatorC"
H = json.loads((TINY / "card.json").read_text())["forecast"]["dt"]
OUT = ["C_L_mean", "C_L_std", "alpha_mean", "Cp_mean[3]", "Cp_std[5]", "xi_mean[2]", "spread", "innovation_rms",
       "prior_inflation"]
INT_OUT = ["n_assimilated", "cycle", "gramian_rank", "n_rejected", "rejected_total", "ensemble_status"]


@pytest.fixture(scope="module")
def fmu(tmp_path_factory) -> Path:
    from orchestration.fmubuild.native import build_native_fmu

    def cpu():  # this process and the compiler it waits for: the budget, independent of a shared machine's load
        c = resource.getrusage(resource.RUSAGE_CHILDREN)
        return time.process_time() + c.ru_utime + c.ru_stime

    t = cpu()
    path = build_native_fmu(TINY, tmp_path_factory.mktemp("native"))
    assert cpu() - t < 30  # the build budget (≈ 3 s of CPU on the AMD box)
    return path


def _cp(k):
    cp = -0.4 + 0.05 * np.sin(np.arange(11) + k)
    if k % 3 == 2:
        cp[[1, 6]] = np.nan
    return cp


def test_model_description(fmu):
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    cs = md.coSimulation
    assert cs.modelIdentifier == ID and not cs.canHandleVariableCommunicationStepSize
    assert md.defaultExperiment.stepSize == str(H) or float(md.defaultExperiment.stepSize) == H
    vs = {v.name: v for v in md.modelVariables}
    assert all(np.isnan(float(vs[f"Cp[{i}]"].start)) for i in range(1, 12))
    assert {v.name for v in variables()} == set(vs)
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    listed = [f.get("name") for f in root.iter("File")]
    names = set(zipfile.ZipFile(fmu).namelist())
    assert listed and all(f"sources/{f}" in names for f in listed) and "sources/lgn.h" in names
    header = zipfile.ZipFile(fmu).read("sources/lgn_vars.h").decode()
    for v in variables():  # the value references the C uses are the XML's
        assert re.search(rf"#define {v.macro} {v.vr}u /\* {v.type} ", header), v
        assert vs[v.name].valueReference == v.vr
    table = ESTIMATOR_BY_NAME  # names, types, units and defaults are the Python FMU's signal table's
    for v in variables():
        row = table.get(v.name.split("[")[0])
        if row is not None:
            assert (v.type, v.causality) == (row.type, row.causality), v


def test_parameter_defaults_are_the_tables(fmu):
    """What the C starts from (read back before initialisation) is the model description's start."""
    md = read_model_description(str(fmu))
    with FMU(fmu, "defaults") as e:
        e.call("setupExperiment", None, 0.0)
        e.call("enterInitializationMode")
        for v in md.modelVariables:
            if v.causality != "parameter":
                continue
            if v.type == "Real":
                got = e.real([v.name])[0]
            elif v.type == "Integer":
                got = e.integer([v.name])[0]
            elif v.type == "Boolean":
                got = e.call("getBoolean", [v.valueReference])[0]
            else:
                got = e.string(v.name)
            want = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true", "String": str}[v.type](v.start)
            assert got == want and got == default(v.name), v.name
        for v in md.modelVariables:  # the outputs before the first step: their start values (prior_inflation 1)
            if v.causality == "output" and v.type in ("Real", "Integer") and v.start is not None and "[" not in v.name:
                got = (e.real if v.type == "Real" else e.integer)([v.name])[0]
                assert got == float(v.start), v.name


def test_links_only_libc_and_libm(fmu, tmp_path):
    if shutil.which("ldd") is None:
        pytest.skip("no ldd (glibc's libc-bin, on every Debian machine and in CI, so CI runs this)")
    so = tmp_path / "x.so"
    so.write_bytes(zipfile.ZipFile(fmu).read(f"binaries/linux64/{ID}.so"))
    libs = [line.split()[0] for line in subprocess.run(["ldd", str(so)], capture_output=True, text=True,
                                                           check=True).stdout.splitlines()]
    allowed = re.compile(r"^(linux-vdso\.so\.1|/lib64/ld-linux-x86-64\.so\.2|lib(c|m|dl)\.so\.6)$")
    assert libs and all(allowed.match(Path(s).name if s.startswith("/") and "ld-linux" not in s else s)
                        for s in libs), libs


def _fmpy_run(fmu, n, params):
    with FMU(fmu, "native") as e:
        e.initialize(params)
        rows = []
        for k in range(n):
            e.set({f"Cp[{i + 1}]": v for i, v in enumerate(_cp(k))})
            e.do_step(k * H, H)
            rows.append([*e.real(OUT), *e.integer(INT_OUT)])
    return np.array(rows)


@pytest.mark.parametrize("params", [{}, {"adaptive_inflation": "enkf_n", "predictive_error": False}],
                         ids=["defaults", "enkf-n"])
def test_fmpy_run_equals_the_c_session(fmu, core_for, params):
    got = _fmpy_run(fmu, 4, {"ensemble_size": 24, "seed": 3, "variant": "auto", **params})
    s = core_for(TINY).session(ensemble_size=24, seed=3, **params)
    for k in range(4):
        s.step(_cp(k))
        o = s.outputs()
        ref = [*o["C_L"], o["alpha"][0], o["Cp"][0][2], o["Cp"][1][4], o["xi"][0][1], o["spread"],
               o["innovation_rms"], o["prior_inflation"], *(o[n] for n in INT_OUT)]
        np.testing.assert_allclose(got[k], ref, rtol=1e-13, atol=0)
    assert list(got[:, -6]) == [11, 11, 9, 11] and list(got[:, -5]) == [1, 2, 3, 4]
    assert (got[:, OUT.index("prior_inflation")] != 1.0).all() == bool(params)


def _raw_run(fmu, ys, params=None):
    """(status of fmi2DoStep, n_rejected, rejected_total, ensemble_status, messages) per cycle."""
    rows = []
    with FMU(fmu, "health") as e:
        e.initialize({"ensemble_size": 24, "seed": 3, **(params or {})})
        for k, y in enumerate(ys):
            e.set({f"Cp[{i + 1}]": float(v) for i, v in enumerate(y)})
            before = len(e.messages)
            status = e.fmu.fmi2DoStep(e.fmu.component, k * H, H, 1)  # the raw status (FMU.do_step raises > warning)
            rows.append((status, *e.integer(["n_rejected", "rejected_total", "ensemble_status"]), e.messages[before:]))
    return rows


def test_a_bad_reading_is_dropped_with_a_warning(fmu):
    """Issue 25's row on the native unit: one Cp = 1e6 is rejected by the gate (fmi2Warning, the reason
    logged, n_rejected 1), then every cycle is fmi2OK again."""
    ys = [_cp(k) for k in range(6)]
    ys[3][2] = 1e6
    rows = _raw_run(fmu, ys)
    assert [r[0] for r in rows] == [0, 0, 0, 1, 0, 0]
    assert [r[1:4] for r in rows] == [(0, 0, 0)] * 3 + [(1, 1, 0)] + [(0, 1, 0)] * 2
    assert any("rejected by the innovation gate" in m for m in rows[3][4])


def test_stuck_sensors_and_a_collapse_are_warnings(fmu):
    """The same readings for 12 cycles: from the 10th all 11 sensors count as stuck (fmi2Warning, the
    reason logged); a collapse floor above the spread flags every cycle (ensemble_status 1)."""
    ys = [_cp(0)] * 12
    rows = _raw_run(fmu, ys)
    assert [r[0] for r in rows] == [0] * 9 + [1] * 3 and [r[1] for r in rows] == [0] * 9 + [11] * 3
    assert all("stuck" in r[4][0] for r in rows[9:]) and rows[-1][2] == 0  # stuck is not counted by the gate
    rows = _raw_run(fmu, ys[:2], {"collapse_fraction": 1e3, "stuck_cycles": 0})
    assert [(r[0], r[3]) for r in rows] == [(1, 1), (1, 1)] and "ensemble collapsed" in rows[0][4][0]


def test_state_table_and_named_errors(fmu):
    with FMU(fmu, "states") as e:
        with pytest.raises(FMUCallError, match="fmi2DoStep called in state instantiated"):
            e.do_step(0.0, H)
        e.initialize({"ensemble_size": 10})
        with pytest.raises(FMUCallError, match="fixed: it can be set only before"):
            e.set({"ensemble_size": 20})
        with pytest.raises(FMUCallError, match="differs from the model's forecast step"):
            e.do_step(0.0, 2 * H)
        e.set({"Cp[1]": float("inf")})
        with pytest.raises(FMUCallError, match=r"Cp\[1\] = inf"):
            e.do_step(0.0, H)
        with pytest.raises(FMUCallError, match="fmi2DoStep called in state error"):
            e.do_step(0.0, H)
    with FMU(fmu, "bad") as e:
        with pytest.raises(FMUCallError, match="variant: got 'kalman'"):
            e.initialize({"variant": "kalman"})
    with FMU(fmu, "bad") as e:
        with pytest.raises(FMUCallError, match="adaptive_inflation: got 'anderson', expected one of 'none', 'enkf_n'"):
            e.initialize({"adaptive_inflation": "anderson"})
    with FMU(fmu, "bad") as e:
        with pytest.raises(FMUCallError, match="recovery_ratio"):
            e.initialize({"recovery_ratio": -1.0})


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        pytest.skip("no C compiler (cc or $CC) for the test host; .ci/run installs gcc, so CI runs this")
    exe = tmp_path_factory.mktemp("chost") / "c_host"
    subprocess.run([cc, "-O1", "-o", str(exe), str(ROOT / "tests" / "orchestration" / "c_host.c"), "-ldl"], check=True)
    return exe


def test_c_host_under_env_i_without_libpython(fmu, host, tmp_path):
    md = read_model_description(str(fmu))
    zipfile.ZipFile(fmu).extractall(tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = tmp_path / "binaries" / "linux64" / f"{ID}.so"
    out = subprocess.run(["env", "-i", str(host), str(binary), md.guid, (tmp_path / "resources").as_uri(), "3", repr(H),
                          str(vr["C_L_mean"]), f"i:{vr['ensemble_size']}=24", f"i:{vr['seed']}=3",
                          *[f"r:{vr[f'Cp[{i + 1}]']}={float(v)!r}" for i, v in enumerate(_cp(0))]],
                         capture_output=True, text=True, timeout=60)
    text = out.stdout + out.stderr
    steps = [line for line in text.splitlines() if line.startswith("step")]
    assert out.returncode == 0 and "exit 0" in text and len(steps) == 3 and all("status=0" in s for s in steps), text
    assert "maps libpython 0" in text, text
    ref = _fmpy_run(fmu, 1, {"ensemble_size": 24, "seed": 3})
    assert float(steps[0].split("out=")[1]) == pytest.approx(ref[0, 0], rel=1e-13)


def test_runs_in_libcosim(fmu):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    ex = CosimExecution.from_step_size(step_size=int(round(H * 1e9)))
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(fmu), instance_name="native"))
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
    ex.integer_initial_value(i, refs["ensemble_size"], 24)
    for j, v in enumerate(_cp(0)):
        ex.real_initial_value(i, refs[f"Cp[{j + 1}]"], float(v))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    for _ in range(3):
        assert ex.step()
    cl, = obs.last_real_values(i, [refs["C_L_mean"]])
    n, = obs.last_integer_values(i, [refs["cycle"]])
    assert np.isfinite(cl) and cl != 0.0 and n == 3


def test_runs_in_ecospy(fmu):
    from ecospy import EcosSimulation, EcosSimulationStructure

    ss = EcosSimulationStructure()
    ss.add_model("native", fmu)
    ss.add_parameter_set("init", {"native::ensemble_size": 24, "native::Cp[1]": -0.4})
    with EcosSimulation(structure=ss, step_size=H) as sim:
        sim.init(parameter_set="init")
        sim.step(3)
        assert sim.get_integer("native::cycle") == 3 and sim.get_integer("native::n_assimilated") == 1
        assert np.isfinite(sim.get_real("native::C_L_mean")) and sim.get_real("native::C_L_mean") != 0.0
        sim.terminate()
