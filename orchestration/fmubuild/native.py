"""Build the Python-free estimator FMU, ``LatentGustEstimatorC.fmu`` (FMI 2.0 co-simulation).

From a model artifact: ``estimator_fmu.native.codegen`` writes the C sources (the hand-written
``lgn*.c`` plus the generated ``lgn_model.c`` and ``lgn_vars.h``) and the model description; the
system compiler (``$CC`` or ``cc``) builds ``binaries/linux64/LatentGustEstimatorC.so`` with
portable flags (baseline x86-64 plus AVX2+FMA clones of the hot loops, chosen at load time);
the sources go into ``sources/`` (listed in ``<SourceFiles>``) so a host on another platform can
build it. Only libc and libm are linked. ``python -m orchestration.fmubuild --model DIR`` calls
:func:`build_native_fmu` after the Python FMUs.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

from estimator_fmu.native.codegen import CFLAGS, MODEL_ID, generate, model_description

from .build import BuildError

README = """LatentGustEstimatorC: the latent-space EnKF in C (no Python). Build elsewhere with
  cc -std=gnu99 -O3 -fPIC -fno-math-errno -fno-trapping-math -shared -fvisibility=hidden -o {id}.so *.c -lm
(any C99 compiler with GCC vector extensions; see docs/native-estimator.md in the LatentGust repository).
"""


def build_native_fmu(model: str | os.PathLike, out_dir: str | os.PathLike) -> Path:
    """Build ``out_dir/LatentGustEstimatorC.fmu`` for the model artifact ``model`` (atomically)."""
    model, out_dir = Path(model), Path(out_dir)
    if not (model / "card.json").is_file():
        raise BuildError(f"model artifact {model} has no card.json (the native estimator compiles the model in)")
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler {cc!r} on PATH: the native estimator needs one (apt-get install gcc, "
                         "or set CC)")
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fmubuild-native-") as tmp:
        tmp = Path(tmp)
        src = tmp / "sources"
        info = generate(model, src)
        lib = tmp / f"{MODEL_ID}.so"
        cmd = [cc, *CFLAGS, "-shared", "-fvisibility=hidden", "-o", str(lib), *[str(src / s) for s in info["sources"]],
               "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise BuildError(f"compiling the native estimator failed: {' '.join(cmd)}\n{res.stderr}")
        xml = model_description(info["guid"], info["dt"], info["name"], info["sources"])
        final = out_dir / f"{MODEL_ID}.fmu"
        part = out_dir / f".{MODEL_ID}.fmu.{os.getpid()}.part"
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(lib, f"binaries/linux64/{MODEL_ID}.so")
            for f in sorted(src.iterdir()):
                if f.name != "lgn_hooks.c":
                    z.write(f, f"sources/{f.name}")
            z.writestr("documentation/README.txt", README.format(id=MODEL_ID))
        os.replace(part, final)
    return final
