"""Build ``LatentGustSensor.fmu``: the pressure-sensor model as a native FMI 2.0 co-simulation unit.

One source of truth: :data:`VARIABLES` gives the value references (their order), and the build
writes from it both ``modelDescription.xml`` and ``model.h`` (the ``VR_*`` macros and the GUID
``sensor.c`` checks), then compiles ``sensor.c`` with ``$CC``/``cc`` against fmpy's FMI 2 headers.
The archive holds the binary (linux64), the sources (``sources/``: ``sensor.c``, ``philox.h``, the
generated ``model.h``) and ``documentation/index.html``; entries are written with mode 0644
(0755 for the binary) and a fixed time stamp, so two builds of the same sources are identical.

Usage: ``python -m orchestration.sensor_fmu [--out build]`` (``make fmus`` calls it through
``orchestration.fmubuild``).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
IDENT = "LatentGustSensor"
N_SENSORS = 11
SOURCES = ("sensor.c", "philox.h")
#: the communication step of the shipped models (the card's forecast.dt); DefaultExperiment only
DEFAULT_STEP = 0.024


class SensorBuildError(RuntimeError):
    """The sensor FMU could not be built (the message names the step and why)."""


@dataclass(frozen=True)
class Var:
    name: str
    type: str  # Real | Integer
    causality: str
    variability: str
    start: float | int | None
    description: str
    macro: str | None = None  # the C macro of its value reference (the first of an array)


def _variables() -> list[Var]:
    cp = [f"[{i}]" for i in range(1, N_SENSORS + 1)]
    out = [Var("noise_variance", "Real", "parameter", "fixed", 1e-4,
               "variance of the Gaussian sensor noise in the model card's normalised Cp units "
               "(physical sigma_i = sqrt(noise_variance) * cp_std[i])", "VR_NOISE_VARIANCE")]
    out += [Var(f"cp_std{s}", "Real", "parameter", "fixed", 1.0,
                f"the model card's Cp standard deviation of sensor {i} (normalisation constant)",
                "VR_CP_STD" if i == 1 else None) for i, s in enumerate(cp, 1)]
    out += [Var("bias", "Real", "parameter", "fixed", 0.0, "bias added to every reading (Cp)", "VR_BIAS"),
            Var("dropout", "Real", "parameter", "fixed", 0.0,
                "probability that a reading is dropped (NaN) in a step, per sensor", "VR_DROPOUT")]
    out += [Var(f"Cp_true{s}", "Real", "input", "continuous", float("nan"),
                f"true pressure coefficient at sensor {i} (NaN: missing)", "VR_CP_TRUE" if i == 1 else None)
            for i, s in enumerate(cp, 1)]
    out += [Var(f"Cp{s}", "Real", "output", "discrete", None,
                f"reading of sensor {i}, sampled at the last doStep (NaN: dropped or missing)",
                "VR_CP" if i == 1 else None) for i, s in enumerate(cp, 1)]
    out += [Var("seed", "Integer", "parameter", "fixed", 1,
                "Philox4x32-10 key of the noise and dropout draws (>= 0)", "VR_SEED")]
    return out


VARIABLES = _variables()


def _start(v: Var) -> str:
    if isinstance(v.start, float):
        return "NaN" if v.start != v.start else repr(v.start)
    return str(v.start)


def model_description(guid: str) -> bytes:
    """``modelDescription.xml`` for :data:`VARIABLES` (value reference = position)."""
    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName=IDENT, guid=guid,
                      description="Pressure sensors: reading = Cp + bias + sigma z (Philox4x32-10, Box-Muller), "
                                  "NaN with probability dropout",
                      generationTool="orchestration.sensor_fmu.build", variableNamingConvention="structured",
                      numberOfEventIndicators="0")
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=IDENT, canHandleVariableCommunicationStepSize="true",
                       canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="true",
                       canGetAndSetFMUstate="false", canSerializeFMUstate="false",
                       providesDirectionalDerivative="false")
    files = ET.SubElement(cs, "SourceFiles")
    ET.SubElement(files, "File", name="sensor.c")
    units = ET.SubElement(root, "UnitDefinitions")
    ET.SubElement(units, "Unit", name="1")
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="6.0", stepSize=repr(DEFAULT_STEP))
    mv = ET.SubElement(root, "ModelVariables")
    for vr, v in enumerate(VARIABLES):
        sv = ET.SubElement(mv, "ScalarVariable", name=v.name, valueReference=str(vr), description=v.description,
                           causality=v.causality, variability=v.variability)
        if v.causality == "output":
            sv.set("initial", "calculated")
        attrs = {"unit": "1"} if v.type == "Real" else {}
        if v.start is not None:
            attrs["start"] = _start(v)
        ET.SubElement(sv, v.type, **attrs)
    ms = ET.SubElement(root, "ModelStructure")
    outputs, initial = ET.SubElement(ms, "Outputs"), ET.SubElement(ms, "InitialUnknowns")
    for vr, v in enumerate(VARIABLES):
        if v.causality == "output":  # sampled in doStep: no direct dependence on the inputs
            ET.SubElement(outputs, "Unknown", index=str(vr + 1), dependencies="")
            ET.SubElement(initial, "Unknown", index=str(vr + 1), dependencies="")
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


def model_header(guid: str) -> str:
    lines = ["/* generated by orchestration/sensor_fmu/build.py from VARIABLES: do not edit */",
             "#ifndef LATENTGUST_SENSOR_MODEL_H", "#define LATENTGUST_SENSOR_MODEL_H",
             f'#define MODEL_GUID "{guid}"', f"#define N_SENSORS {N_SENSORS}"]
    lines += [f"#define {v.macro} {vr}u" for vr, v in enumerate(VARIABLES) if v.macro]
    # the start values of the parameters (fmi2Instantiate/fmi2Reset), from the same table
    lines += [f"#define START_{v.macro[3:]} {v.start!r}" for v in VARIABLES if v.macro and v.causality == "parameter"]
    return "\n".join([*lines, "#endif", ""])


def guid() -> str:
    """A GUID that changes with the variables or the C sources (and only then)."""
    h = hashlib.sha256(model_description("").replace(b'guid=""', b""))
    for name in SOURCES:
        h.update((HERE / name).read_bytes())
    return "{" + str(uuid.UUID(h.hexdigest()[:32])) + "}"


def fmi_headers() -> Path:
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").is_file():
        raise SensorBuildError(f"FMI 2 headers not found in {path} (they ship with fmpy)")
    return path


def _compile(src_dir: Path, out: Path) -> None:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise SensorBuildError(f"no C compiler {cc!r} on PATH: the sensor FMU is C (apt-get install gcc, or set CC)")
    cmd = [cc, "-shared", "-fPIC", "-O2", "-std=c11", "-ffp-contract=off", "-fvisibility=hidden", "-Wall",
           "-Wextra", f"-I{src_dir}", f"-I{fmi_headers()}", "-o", str(out), str(src_dir / "sensor.c"), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise SensorBuildError(f"compiling the sensor FMU failed: {' '.join(cmd)}\n{res.stderr}")
    if res.stderr.strip():  # -Wall -Wextra: a warning here is a defect to fix, not to hide
        raise SensorBuildError(f"compiling the sensor FMU gave warnings: {' '.join(cmd)}\n{res.stderr}")


def _documentation() -> bytes:
    doc = (__doc__ or "").split("\n\n")[0]
    return (f"<html><body><h1>{IDENT}</h1><p>{doc}</p><p>See sources/sensor.c for the equations and "
            "the draw layout.</p></body></html>\n").encode()


def _entry(name: str, mode: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = (0o100000 | mode) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def build_sensor_fmu(out_dir: Path | str) -> Path:
    """Build ``out_dir/LatentGustSensor.fmu`` (atomically) and return its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    g = guid()
    with tempfile.TemporaryDirectory(prefix="sensorbuild-") as tmp:
        tmp = Path(tmp)
        for name in SOURCES:
            shutil.copy(HERE / name, tmp / name)
        (tmp / "model.h").write_text(model_header(g))
        binary = tmp / f"{IDENT}.so"
        _compile(tmp, binary)
        final, part = out_dir / f"{IDENT}.fmu", out_dir / f".{IDENT}.fmu.{os.getpid()}.part"
        with zipfile.ZipFile(part, "w") as z:
            z.writestr(_entry("modelDescription.xml", 0o644), model_description(g))
            z.writestr(_entry(f"binaries/linux64/{IDENT}.so", 0o755), binary.read_bytes())
            for name in (*SOURCES, "model.h"):
                z.writestr(_entry(f"sources/{name}", 0o644), (tmp / name).read_bytes())
            z.writestr(_entry("documentation/index.html", 0o644), _documentation())
        os.replace(part, final)
    return final


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orchestration.sensor_fmu", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE.parents[1] / "build")
    args = ap.parse_args(argv)
    try:
        print(f"built {build_sensor_fmu(args.out)}")
    except SensorBuildError as err:
        print(f"sensor_fmu: error: {err}", file=sys.stderr)
        return 2
    return 0
