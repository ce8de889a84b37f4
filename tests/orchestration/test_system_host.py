"""The estimator FMU in a host process that is not Python (a C program, as a system-level
tool would load it): the shim loads libpython by its soname, the embedded interpreter finds the
packages through PYTHONPATH under ``env -i`` with only the documented variables and another
python3 first on PATH. The packages are a copy of the building venv's (numpy, scipy, torch,
safetensors and what they require, at another path), and the host runs in a private mount
namespace where the building venv and the checkout are empty folders: outputs match the fmpy run,
and an error still comes back as fmi2Error."""

import importlib.metadata
import json
import os
import re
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
ROOT = HERE.parents[1]
#: what the estimator FMU imports from the host's site-packages (docs/cosim.md, the C-host recipe)
PACKAGES = ("numpy", "scipy", "torch", "safetensors")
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


def _distributions(names) -> list[importlib.metadata.Distribution]:
    """The installed distributions ``names`` and everything they require (markers evaluated)."""
    from packaging.requirements import Requirement

    todo, seen = list(names), {}
    while todo:
        name = re.sub(r"[-_.]+", "-", todo.pop()).lower()
        if name in seen:
            continue
        seen[name] = dist = importlib.metadata.distribution(name)
        for r in dist.requires or []:
            req = Requirement(r)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                todo.append(req.name)
    return list(seen.values())


def _link_or_copy(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)  # same file system: a second name for each file (a few seconds, no space)
    except OSError:
        shutil.copy2(src, dst)


@pytest.fixture(scope="module")
def elsewhere(tmp_path_factory) -> Path:
    """A site-packages at another path holding a copy of the building venv's distributions the
    estimator FMU needs (hard links where the file system allows, else copies); the project
    itself (its editable install) is not among them."""
    src = Path(site.getsitepackages()[0])
    dst = tmp_path_factory.mktemp("elsewhere") / "lib" / "python3.11" / "site-packages"
    for dist in _distributions(PACKAGES):
        for f in dist.files or []:
            path = Path(dist.locate_file(f))
            if path.is_file() and path.resolve().is_relative_to(src.resolve()):
                _link_or_copy(path, dst / path.resolve().relative_to(src.resolve()))
    return dst


@pytest.fixture(scope="module")
def hidden(tmp_path_factory) -> list[str]:
    """A command prefix that runs the rest in a private mount namespace where the building venv
    and the checkout are empty folders (``unshare``; as another user than root, in a user
    namespace)."""
    unshare = shutil.which("unshare")
    empty = tmp_path_factory.mktemp("empty")
    targets = sorted({str(Path(sys.prefix).resolve()), str(ROOT.resolve())})
    # a venv inside the checkout (make setup's .venv) is hidden with it: mounting over the checkout
    # first would leave no mount point for the venv
    targets = [t for t in targets if not any(t.startswith(o + "/") for o in targets)]
    script = "".join(f"mount --bind {empty} {t} && " for t in targets) + 'exec "$@"'
    prefix = [unshare or "unshare", "--mount", *([] if os.geteuid() == 0 else ["--map-root-user"]),
              "sh", "-c", script, "hidden"]
    probe = subprocess.run([*prefix, "sh", "-c", f"test ! -e {Path(sys.prefix).resolve() / 'pyvenv.cfg'}"],
                           capture_output=True, text=True) if unshare else None
    if probe is None or probe.returncode != 0:
        pytest.skip("cannot hide the venv in a private mount namespace here (unshare --mount not permitted: "
                    f"{probe.stderr.strip() if probe else 'no unshare'}); CI runs as root, where it is")
    return prefix


def _documented_env(tmp_path, site_packages: Path) -> dict:
    """Only the documented variables (docs/cosim.md): PYTHONHOME (the installation with the standard
    library), PYTHONPATH (site-packages with the FMU's packages), LD_LIBRARY_PATH (where the loader
    finds libpython by its soname); and another python3 first on PATH."""
    fake = tmp_path / "bin"
    fake.mkdir(exist_ok=True)
    other = shutil.which("python3", path="/usr/bin:/bin")  # a real other interpreter where there is one
    if not (fake / "python3").exists():
        if other and Path(other).resolve() != Path(sys.executable).resolve():
            (fake / "python3").symlink_to(other)  # without PYTHONHOME its stdlib would be taken: numpy fails
        else:
            (fake / "python3").write_text("#!/bin/sh\nexit 1\n")
            (fake / "python3").chmod(0o755)
    return {"PATH": f"{fake}:/usr/bin:/bin", "PYTHONHOME": sys.base_prefix, "PYTHONPATH": str(site_packages),
            "LD_LIBRARY_PATH": sysconfig.get_config_var("LIBDIR")}


def test_no_path_of_the_build_machine_is_in_the_binaries(fmus, tmp_path):
    """The shim names libpython by its soname only; neither the venv nor the interpreter's folder
    is baked into a binary."""
    with zipfile.ZipFile(fmus["estimator"]) as z:
        blobs = [z.read(n) for n in z.namelist() if n.startswith("binaries/")]
    for path in (sys.prefix, sys.base_prefix, sysconfig.get_config_var("LIBDIR")):
        assert not any(path.encode() in b for b in blobs), path
    assert any(sysconfig.get_config_var("INSTSONAME").encode() in b for b in blobs)


def _run(host, hidden, fmu, tmp_path, site_packages, args, n=3):
    md = read_model_description(str(fmu))
    d = tmp_path / "unzipped"
    zipfile.ZipFile(fmu).extractall(d)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    binary = d / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    out = subprocess.run([*hidden, str(host), str(binary), md.guid, (d / "resources").as_uri(), str(n), repr(H),
                          str(vr["C_L_mean"]), *[a.format(**vr) if "{" in a else a for a in args]],
                         capture_output=True, text=True, env=_documented_env(tmp_path, site_packages), timeout=240,
                         cwd=tmp_path)
    return out.stdout + out.stderr


@pytest.fixture
def model(model_path, tmp_path) -> Path:
    """The fixture model copied out of the checkout (which the host cannot see)."""
    return Path(shutil.copytree(model_path, tmp_path / "model"))


def test_estimator_in_a_c_host(host, hidden, elsewhere, fmus, model, tmp_path):
    text = _run(host, hidden, fmus["estimator"], tmp_path, elsewhere,
                [f"s:{{model_path}}={model}", "i:{ensemble_size}=20"])
    steps = [line for line in text.splitlines() if line.startswith("step")]
    assert "exit 0" in text and len(steps) == 3 and all("status=0" in s for s in steps), text
    got = [float(s.split("out=")[1]) for s in steps]
    with FMU(fmus["estimator"], "ref") as e:  # the same run through fmpy (inputs stay missing)
        e.initialize({"model_path": str(model), "ensemble_size": 20})
        ref = []
        for k in range(3):
            e.do_step(k * H, H)
            ref.append(e.real(["C_L_mean"])[0])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)


def test_the_building_venv_is_out_of_the_hosts_sight(host, hidden, fmus, model, tmp_path):
    """The control: the same run pointed at the building venv's own site-packages finds nothing
    there (the mount namespace hides it: torch, which only the venv has, is missing), so the run
    above used the copy."""
    text = _run(host, hidden, fmus["estimator"], tmp_path, Path(site.getsitepackages()[0]),
                [f"s:{{model_path}}={model}"], n=1)
    assert "exit 3" in text and "ModuleNotFoundError: No module named" in text, text


def test_error_status_in_a_c_host(host, hidden, elsewhere, fmus, tmp_path):
    text = _run(host, hidden, fmus["estimator"], tmp_path, elsewhere, [f"s:{{model_path}}={tmp_path / 'none'}"], n=1)
    assert "exit 3" in text and "ArtifactNotFoundError" in text and "status=3" in text, text
