"""The files an FMU writes for its host (the solver's ``crop_file``, the estimator's
``vorticity_file`` and ``vorticity_std_file``): checked at fmi2ExitInitializationMode, before any
work, and written atomically — a reader sees the old file, the new one or none, and a failed write
leaves nothing behind. Either way a failure is a :class:`ContractError` naming the parameter and
its value (one line in the FMU's log, no traceback).
"""

from __future__ import annotations

import os
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

from .errors import ContractError

#: what a file parameter must be
EXPECTED = "a file in an existing, writable folder (empty: not written)"
#: marks a temporary file beside its destination (``solver_fmu.files.TMP_MARK``: a sweeper's pattern)
TMP_MARK = ".tmp-"


def check_output_file(argument: str, path: str) -> None:
    """Raise :class:`ContractError` unless ``path`` (empty: nothing is written) can be written: not
    a folder, in a folder that exists and takes a new file (probed by creating and removing one, so
    a read-only file system and the user's rights both count). Creates nothing."""
    if not path:
        return
    p = Path(path)
    if p.is_dir():
        raise ContractError(argument, path, f"{EXPECTED}: it is a folder")
    folder = p.parent
    if not folder.is_dir():
        what = "is a file" if folder.exists() else "does not exist"
        raise ContractError(argument, path, f"{EXPECTED}: folder {str(folder)!r} {what}")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=f".{p.name}{TMP_MARK}probe-")
    except OSError as err:
        raise ContractError(argument, path, f"{EXPECTED}: folder {str(folder)!r} is not writable "
                            f"({err.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def write_atomic(argument: str, path: str, write: Callable[[BinaryIO], None]) -> None:
    """Write ``path`` (named by the parameter ``argument``) through ``write(file)`` under a
    temporary name beside it, then rename it into place; on an ``OSError`` (the folder removed or
    full since the check) the temporary file is removed and a :class:`ContractError` raised."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}{TMP_MARK}{os.getpid()}-{uuid.uuid4().hex[:8]}")
    try:
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, p)
    except OSError as err:
        raise ContractError(argument, path, f"{EXPECTED}: writing it failed ({err.strerror})") from None
    finally:
        if tmp.exists():
            tmp.unlink()
