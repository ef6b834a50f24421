"""Compiling an FMU's binary and packing the ``.fmu``: one way for every FMU of the project.

Each binary is the FMI plumbing written once (``fmu/c/fmi2_common.c`` with ``fmu_model.h``),
the FMU's model file and its generated ``fmu_variables.h``, compiled with the kernel's flags
(``KERNEL_CFLAGS`` of controller/planner/layout.py: no fast-math, so that the planner FMU and the
Python planner agree bit for bit) against the project's own FMI 2.0 headers (``fmu/c/fmi2*.h``,
ABI-identical to the standard's: building needs no FMPy).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path

from controller.planner.layout import KERNEL_CFLAGS, SHARED_LIBRARY_FLAGS

from .errors import FmuBuildError

HERE = Path(__file__).resolve().parent
C_DIR = HERE / "c"
CFLAGS = (*KERNEL_CFLAGS, *SHARED_LIBRARY_FLAGS)  # the kernel's flags, as setup.py and _binding use them
EXTRA_CFLAGS = ("-fvisibility=hidden",)  # export only the fmi2* functions (FMI2_Export), not ebp_* or model_*
#: the FMI plumbing every FMU's binary holds (``fmu_model.h``: its contract with the model file)
COMMON_SOURCES = ("fmi2_common.c", "fmu_model.h")
VARIABLES_HEADER = "fmu_variables.h"


def fmi_headers_dir() -> Path:
    """The directory of the FMI 2.0 headers ``fmi2Functions.h``, ``fmi2FunctionTypes.h`` and
    ``fmi2TypesPlatform.h``: the project's own, shipped as package data beside the FMU's sources."""
    cand = HERE / "c"
    missing = [h for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h") if not (cand / h).is_file()]
    if missing:
        raise FmuBuildError(f"FMI 2.0 headers missing under {cand}: {', '.join(missing)} (a broken install?)")
    return cand


def platform_dir() -> str:
    if sys.platform.startswith("linux") and ctypes.sizeof(ctypes.c_void_p) == 8:
        return "linux64"
    raise FmuBuildError(f"building the binary is supported on linux64 only (this is {sys.platform})")


def compile_binary(sources_dir: Path, files: tuple[str, ...], out: Path) -> None:
    """Compiles ``files`` of ``sources_dir`` into the shared library ``out`` (fmu/c's FMI headers)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise FmuBuildError("no C compiler found (set CC or install gcc)")
    cmd = [
        cc,
        *CFLAGS,
        *EXTRA_CFLAGS,
        f"-I{fmi_headers_dir()}",
        f"-I{sources_dir}",
        *(str(sources_dir / f) for f in files),
        "-o",
        str(out),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise FmuBuildError(f"compiling the FMU failed ({' '.join(cmd)}):\n{proc.stderr}")


def guid_of(parts: Iterator[bytes]) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"


def common_sources() -> dict[str, bytes]:
    """The FMI plumbing's sources by file name (:data:`COMMON_SOURCES`)."""
    return {name: (C_DIR / name).read_bytes() for name in COMMON_SOURCES}


def write_fmu(
    out_path: Path,
    model_name: str,
    model_description: bytes,
    sources: Mapping[str, bytes],
    resources: Mapping[str, bytes] | None = None,
) -> Path:
    """Compiles every ``.c`` of ``sources`` (with :func:`common_sources`, which it adds) into
    ``binaries/<platform>/<model_name>.so`` and writes the ``.fmu`` (modelDescription.xml,
    ``sources/``, ``resources/``) to ``out_path`` through a temporary file: never half an FMU."""
    plat = platform_dir()
    files = {**common_sources(), **sources}
    with tempfile.TemporaryDirectory(prefix="ebplan-fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        for name, data in files.items():
            (src / name).write_bytes(data)
        so = Path(tmp) / f"{model_name}.so"
        compile_binary(src, tuple(sorted(n for n in files if n.endswith(".c"))), so)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        part = out_path.with_name(out_path.name + f".{os.getpid()}.part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("modelDescription.xml", model_description)
            for name in sorted(files):
                zf.write(src / name, f"sources/{name}")
            zf.write(so, f"binaries/{plat}/{model_name}.so")
            for name in sorted(resources or {}):
                zf.writestr(f"resources/{name}", (resources or {})[name])
        part.replace(out_path)
    return out_path
