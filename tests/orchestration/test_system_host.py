"""The estimator FMU in a host process that is not Python (a C program, as a system-level
tool would load it): the shim loads libpython by its soname, the embedded interpreter finds the
packages through PYTHONPATH under ``env -i`` with only the documented variables, another python3
first on PATH and the packages not at the building venv's path; outputs match the fmpy run, and an
error still comes back as fmi2Error."""

import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from orchestration.fmi import FMU

HERE = Path(__file__).parent
H = json.loads((HERE.parent / "fixtures" / "model-tiny" / "card.json").read_text())["forecast"]["dt"]
pytestmark = pytest.mark.slow  # two embedded interpreters importing torch: ≈ 40 s on 2 cores


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        pytest.skip("no C compiler (cc or $CC) for the test host; .ci/run installs gcc, so CI runs this")
    exe = tmp_path_factory.mktemp("chost") / "c_host"
    subprocess.run([cc, "-O1", "-o", str(exe), str(HERE / "c_host.c"), "-ldl"], check=True)
    return exe


def _documented_env(tmp_path) -> dict:
    """Only the documented variables (docs/cosim.md): PYTHONHOME (the installation with the standard
    library), PYTHONPATH (site-packages with the FMU's packages, reached through another path than the
    building venv's: as if it had moved), LD_LIBRARY_PATH (where the loader finds libpython by its
    soname); and another python3 first on PATH."""
    fake = tmp_path / "bin"
    fake.mkdir(exist_ok=True)
    other = shutil.which("python3", path="/usr/bin:/bin")  # a real other interpreter where there is one
    if not (fake / "python3").exists():
        if other and Path(other).resolve() != Path(sys.executable).resolve():
            (fake / "python3").symlink_to(other)  # without PYTHONHOME its stdlib would be taken: numpy fails
        else:
            (fake / "python3").write_text("#!/bin/sh\nexit 1\n")
            (fake / "python3").chmod(0o755)
    moved = tmp_path / "moved-site-packages"
    if not moved.exists():
        moved.symlink_to(Path(site.getsitepackages()[0]))
    return {"PATH": f"{fake}:/usr/bin:/bin", "PYTHONHOME": sys.base_prefix, "PYTHONPATH": str(moved),
            "LD_LIBRARY_PATH": sysconfig.get_config_var("LIBDIR")}


def test_no_path_of_the_build_machine_is_in_the_binaries(fmus, tmp_path):
    """The shim names libpython by its soname only; neither the venv nor the interpreter's folder
    is baked into a binary."""
    with zipfile.ZipFile(fmus["estimator"]) as z:
        blobs = [z.read(n) for n in z.namelist() if n.startswith("binaries/")]
    for path in (sys.prefix, sys.base_prefix, sysconfig.get_config_var("LIBDIR")):
        assert not any(path.encode() in b for b in blobs), path
    assert any(sysconfig.get_config_var("INSTSONAME").encode() in b for b in blobs)


def _run(host, fmu, tmp_path, args, n=3):
    md = read_model_description(str(fmu))
    d = tmp_path / "unzipped"
    zipfile.ZipFile(fmu).extractall(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = d / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    out = subprocess.run([str(host), str(binary), md.guid, (d / "resources").as_uri(), str(n), repr(H),
                          str(vr["C_L_mean"]), *[a.format(**vr) if "{" in a else a for a in args]],
                         capture_output=True, text=True, env=_documented_env(tmp_path), timeout=240)
    return out.stdout + out.stderr


def test_estimator_in_a_c_host(host, fmus, model_path, tmp_path):
    text = _run(host, fmus["estimator"], tmp_path,
                [f"s:{{model_path}}={model_path}", "i:{ensemble_size}=20"])
    steps = [line for line in text.splitlines() if line.startswith("step")]
    assert "exit 0" in text and len(steps) == 3 and all("status=0" in s for s in steps), text
    got = [float(s.split("out=")[1]) for s in steps]
    with FMU(fmus["estimator"], "ref") as e:  # the same run through fmpy (inputs stay missing)
        e.initialize({"model_path": str(model_path), "ensemble_size": 20})
        ref = []
        for k in range(3):
            e.do_step(k * H, H)
            ref.append(e.real(["C_L_mean"])[0])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_error_status_in_a_c_host(host, fmus, tmp_path):
    text = _run(host, fmus["estimator"], tmp_path, [f"s:{{model_path}}={tmp_path / 'none'}"], n=1)
    assert "exit 3" in text and "ArtifactNotFoundError" in text and "status=3" in text, text
