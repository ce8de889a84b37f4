"""Build the solver and estimator FMUs (pythonfmu 0.7, FMI 2 co-simulation, linux64).

Per FMU: ``pythonfmu build`` on the adapter script with its package and the contract package
(``latentgust_contract``: the signal table, the FMU base) copied into ``resources/``
(the estimator's also gets the model artifact as ``resources/model`` when one is given), then
four fixes to what pythonfmu writes:

1. ``binaries/linux64/<id>.so`` becomes the status shim (``fmi2_shim.c``, compiled here with
   ``$CC``/``cc``), which loads the pythonfmu binary (renamed ``<id>_pythonfmu.so``) and maps its
   fmi2Fatal (any Python exception) and fmi2Discard (``do_step`` returned False) to fmi2Error,
   returns fmi2Error for a call that logged an error, loads libpython (by its soname) in a non-Python host, and
   neutralises pythonfmu's double release of its ``pyState`` at exit (offset found with ``nm``);
   the win64 binary is dropped (no shim for it: the FMUs are linux64 only);
2. units: ``<UnitDefinitions>`` and a ``unit`` on every Real, from the adapter's ``units``;
3. ``<InitialUnknowns>`` lists the calculated parameters (FMI 2.0 §2.2.8);
4. a non-finite Real ``start`` is spelled as XML Schema's ``NaN``/``INF``/``-INF``.

Usage: ``python -m orchestration.fmubuild [--out build] [--model DIR] [--only …]``, or the same options as
``latentgust fmu build``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from latentgust_contract.card import SHIPPED_MODEL

ROOT = Path(__file__).resolve().parents[2]
SHIM = Path(__file__).with_name("fmi2_shim.c")
SOLVER = ("solver_fmu", "solver_fmu/fmu/latentgust_solver.py", "solver_fmu.fmu.latentgust_solver", "LatentGustSolver")
#: the shared package staged into every FMU beside the adapter's own
CONTRACT = "latentgust_contract"
ESTIMATOR = ("estimator_fmu", "estimator_fmu/fmu/latentgust_estimator.py", "estimator_fmu.fmu.latentgust_estimator",
             "LatentGustEstimator")


class BuildError(RuntimeError):
    """An FMU could not be built (the message says which step failed and why)."""


#: pythonfmu 0.7's global ``std::shared_ptr<PyState> pyState`` (see fmi2_shim.c, PYSTATE_OFFSET)
PYSTATE_SYMBOL = "_ZN12_GLOBAL__N_17pyStateE"


def _pystate_offset(binary: Path) -> int | None:
    """Offset of pythonfmu's ``pyState`` in its binary (``nm``), or None if not found."""
    nm = shutil.which("nm")
    if nm is None:
        return None
    res = subprocess.run([nm, str(binary)], capture_output=True, text=True)
    for line in res.stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == PYSTATE_SYMBOL:
            return int(parts[0], 16)
    return None


def _compile_shim(out: Path, pystate_offset: int | None = None) -> Path:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler {cc!r} on PATH: the FMU status shim ({SHIM.name}) needs one "
                         "(apt-get install gcc, or set CC)")
    lib = out / "shim.so"
    import sysconfig

    # the soname only (no path of the build machine): the host's loader finds it (ld.so.cache,
    # LD_LIBRARY_PATH); $LATENTGUST_LIBPYTHON overrides it at run time
    libpython = sysconfig.get_config_var("INSTSONAME") or "libpython3.so"
    defs = [f'-DLIBPYTHON="{libpython}"']
    if pystate_offset is not None:
        defs.append(f"-DPYSTATE_OFFSET={pystate_offset:#x}")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", *defs, "-o", str(lib), str(SHIM), "-ldl"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise BuildError(f"compiling the FMU status shim failed: {' '.join(cmd)}\n{res.stderr}")
    return lib


def _stage_package(package: str, dest: Path) -> Path:
    target = dest / package
    shutil.copytree(ROOT / package, target, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return target


#: Python's spelling of the non-finite doubles → XML Schema's (xs:double)
XSD_SPECIAL = {"nan": "NaN", "inf": "INF", "-inf": "-INF"}


#: DefaultExperiment of both Python units: the Fig. 5 duration; the step is the unit's fixed one
DEFAULT_STOP, DEFAULT_STEP = 6.0, 0.024


def _default_step(ident: str, model: Path | None) -> float:
    """The solver's ``communication_step`` default; the estimator's bundled model Δt, else the
    shipped models' 0.024 (a model_path model with another Δt needs the host's step set to it)."""
    import json

    if model is not None:
        return float(json.loads((Path(model) / "card.json").read_text())["forecast"]["dt"])
    if ident == SOLVER[3]:
        from latentgust_contract.signals import SOLVER as SIGNALS

        return float(next(s.default for s in SIGNALS if s.name == "communication_step"))
    return DEFAULT_STEP


def _patch_description(xml: bytes, units: dict[str, str], step: float | None = None) -> bytes:
    root = ET.fromstring(xml)
    if step is not None and root.find("DefaultExperiment") is None:  # before ModelVariables (FMI 2 schema order)
        ex = ET.Element("DefaultExperiment", startTime="0.0", stopTime=repr(DEFAULT_STOP), stepSize=repr(step))
        root.insert(list(root).index(root.find("ModelVariables")), ex)
    used = sorted({units.get(v.get("name"), "1") for v in root.iter("ScalarVariable") if v.find("Real") is not None})
    defs = ET.Element("UnitDefinitions")
    for u in used:
        ET.SubElement(defs, "Unit", name=u)
    # UnitDefinitions come after CoSimulation (FMI 2 schema order: ModelExchange?, CoSimulation?, UnitDefinitions?…)
    cosim = root.find("CoSimulation")
    root.insert(list(root).index(cosim) + 1, defs)
    calculated = []
    for i, v in enumerate(root.find("ModelVariables"), start=1):
        real = v.find("Real")
        if real is not None:
            real.set("unit", units.get(v.get("name"), "1"))
            if real.get("start") in XSD_SPECIAL:  # pythonfmu writes f"{nan:.16g}" = "nan": not an xs:double
                real.set("start", XSD_SPECIAL[real.get("start")])
        if v.get("causality") == "calculatedParameter":
            calculated.append(i)
    if calculated:
        structure = root.find("ModelStructure")
        init = ET.SubElement(structure, "InitialUnknowns")
        for i in calculated:
            ET.SubElement(init, "Unknown", index=str(i), dependencies="")
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def _entry(item: zipfile.ZipInfo, name: str) -> zipfile.ZipInfo:
    """An archive entry with the source entry's time stamp, readable by everyone: 0644, 0755 for a
    shared object (``writestr`` with a bare name stores 0600: another user could not read the FMU)."""
    info = zipfile.ZipInfo(name, date_time=item.date_time)
    info.external_attr = (0o100755 if name.endswith(".so") else 0o100644) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def build_fmu(spec: tuple[str, str, str, str], out_dir: Path, model: Path | None = None) -> Path:
    """Build one FMU into ``out_dir/<id>.fmu`` (atomically) and return its path."""
    package, script, module, ident = spec
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f"fmubuild-{ident}-") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        # the adapter's package and the contract both FMU packages import (signal table, FMU base)
        extra = [str(_stage_package(package, stage)), str(_stage_package(CONTRACT, stage))]
        if model is not None:
            model = Path(model)
            if not (model / "card.json").is_file():
                raise BuildError(f"model artifact {model} has no card.json")
            shutil.copytree(model, stage / "model")
            extra.append(str(stage / "model"))
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
        # --no-variable-step: canHandleVariableCommunicationStepSize false (each unit takes its fixed step,
        # or a whole multiple of it)
        cmd = [sys.executable, "-m", "pythonfmu", "build", "-f", str(ROOT / script), "-d", str(tmp),
               "--no-variable-step", *extra]
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
        raw = tmp / f"{ident}.fmu"
        if res.returncode != 0 or not raw.exists():
            raise BuildError(f"pythonfmu build of {ident} failed:\n{res.stdout}\n{res.stderr}")
        units = importlib.import_module(module).__dict__[ident].units
        if not units:  # filled when an instance registers its variables
            importlib.import_module(module).__dict__[ident](instance_name="build")
        with zipfile.ZipFile(raw) as src:
            (tmp / "pythonfmu.so").write_bytes(src.read(f"binaries/linux64/{ident}.so"))
        offset = _pystate_offset(tmp / "pythonfmu.so")
        if offset is None:
            print(f"fmubuild: warning: {PYSTATE_SYMBOL} not found in pythonfmu's binary (nm missing or another "
                  "pythonfmu version): the exit-time double release it guards against is not patched", file=sys.stderr)
        shim = _compile_shim(tmp, offset)
        final = out_dir / f"{ident}.fmu"
        part = out_dir / f".{ident}.fmu.{os.getpid()}.part"
        with zipfile.ZipFile(raw) as src, zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as dst:
            for item in src.infolist():
                name = item.filename
                if name.startswith("binaries/win64/"):
                    continue
                data = src.read(item)
                if name == "modelDescription.xml":
                    data = _patch_description(data, units, _default_step(ident, model))
                elif name == f"binaries/linux64/{ident}.so":
                    dst.writestr(_entry(item, f"binaries/linux64/{ident}_pythonfmu.so"), data)
                    data = shim.read_bytes()
                dst.writestr(_entry(item, name), data)
        os.replace(part, final)
    return final


def build_all(out_dir: Path, model: Path | None) -> list[Path]:
    from orchestration.sensor_fmu.build import build_sensor_fmu

    return [build_fmu(SOLVER, out_dir), build_fmu(ESTIMATOR, out_dir, model), build_sensor_fmu(out_dir)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestration.fmubuild", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    return run(ap.parse_args(argv))


def add_arguments(ap: argparse.ArgumentParser) -> None:
    """The build's options (``python -m orchestration.fmubuild`` and ``latentgust fmu build``)."""
    ap.add_argument("--out", type=Path, default=ROOT / "build", help="folder the FMUs are written to (default: build/)")
    ap.add_argument("--model", type=Path, default=None,
                    help="model artifact bundled into the estimator FMU (default: none; the FMU then needs "
                         "its model_path parameter)")
    ap.add_argument("--only", choices=["solver", "estimator", "sensor", "native"],
                    help="build one FMU (native: LatentGustEstimatorC, C; needs --model and is built with it)")


def run(args: argparse.Namespace) -> int:
    """Build what ``args`` (of :func:`add_arguments`) asks for; a build error is one line, exit 2."""
    from orchestration.sensor_fmu.build import SensorBuildError, build_sensor_fmu
    from orchestration.ssp import SSPError

    prog = getattr(args, "prog", "fmubuild")
    specs = {"solver": SOLVER, "estimator": ESTIMATOR}
    built = {}
    try:
        if args.model is not None and not (Path(args.model) / "card.json").is_file():  # before any build
            raise BuildError(f"--model: got {str(args.model)!r}, expected a model folder with card.json and "
                             f"weights.safetensors (e.g. {SHIPPED_MODEL})")
        for name, spec in specs.items():
            if args.only in (None, name):
                built[name] = build_fmu(spec, args.out, args.model if name == "estimator" else None)
                print(f"built {built[name]}")
        if args.only in (None, "sensor"):  # the native sensor unit (orchestration/sensor_fmu/)
            built["sensor"] = build_sensor_fmu(args.out)
            print(f"built {built['sensor']}")
        if args.only == "native" or (args.only is None and args.model is not None):  # the C estimator
            from .native import build_native_fmu

            if args.model is None:
                raise BuildError("--only native needs --model (the native estimator compiles the model in)")
            print(f"built {build_native_fmu(args.model, args.out)}")
        from orchestration.crosscheck import build_cross_check

        for d in build_cross_check(args.out / "cross-check", built):
            print(f"cross-check folder {d}")
        if args.model is not None and {"solver", "estimator", "sensor"} <= set(built):  # the loop in one file
            from orchestration.master import CosimCase
            from orchestration.ssp import build_ssp

            print(f"built {build_ssp(args.out / 'LatentGust.ssp', built, CosimCase())} (the Fig. 5 case)")
    except (BuildError, SensorBuildError, SSPError) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    return 0
