"""ctypes binding of the planner's C kernel (``kernel.c``), the only module that loads it.

The ctypes structures are built at import from the ABI table (:mod:`.layout`): there is no hand
copy of ``kernel_abi.h``. Loading the library checks it against the same table: its version, the
size of every struct, the name, offset and size of every field and the value of every constant;
any difference raises :class:`KernelBuildError` naming the struct and field (or define).

The kernel is built at install time by setup.py as a plain shared library next to this file.
In a source checkout without a build (or after editing ``kernel.c`` or a header) it is compiled
on first use with the system C compiler (``layout.KERNEL_CFLAGS``) into a cache directory keyed
by the digest of the sources and flags, so Python always runs the same source the FMU compiles.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any

from . import layout
from .errors import KernelBuildError
from .layout import KERNEL_CFLAGS, LAYOUT, SHARED_LIBRARY_FLAGS, Layout

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "kernel.c"
TIMING_SOURCE = HERE / "timing.c"  # the optimal timing, compiled into the same library
HEADER = HERE / "kernel.h"
TIMING_HEADER = HERE / "timing.h"
ABI_HEADER = HERE / "kernel_abi.h"
#: Everything the library is compiled from (the cache digest and the FMU sources).
SOURCES = tuple(HERE / name for name in layout.KERNEL_SOURCES)
#: The C files of the library, compiled together (setup.py, the on-demand build, the FMU).
C_FILES = tuple(name for name in layout.KERNEL_SOURCES if name.endswith(".c"))
MAX_DIM = LAYOUT.constant("EBP_MAX_DIM")

c_int32 = ctypes.c_int32
c_double = ctypes.c_double
c_void_p = ctypes.c_void_p

_SCALARS: dict[str, Any] = {
    "int32_t": ctypes.c_int32,
    "int64_t": ctypes.c_int64,
    "double": ctypes.c_double,
    "const double *": ctypes.c_void_p,  # the planner stores the address of an owned array
    "double *": ctypes.c_void_p,  # run-time structs: views on a workspace the C code sets up
    "const void *": ctypes.c_void_p,
}


def ctypes_structs(lay: Layout = LAYOUT) -> dict[str, type[ctypes.Structure]]:
    """One ``ctypes.Structure`` per struct of ``lay``, by C name, fields in layout order."""
    out: dict[str, type[ctypes.Structure]] = {}
    for s in lay.structs:
        fields: list[tuple[str, Any]] = []
        for f in s.fields:
            base: Any = out[f.ctype] if f.ctype in out else _SCALARS[f.ctype]
            fields.append((f.name, base if f.length is None else base * lay.length(f)))
        doc = f"``{s.name}`` ({s.doc}), built from layout.py."
        out[s.name] = type(s.name, (ctypes.Structure,), {"_fields_": fields, "__doc__": doc})
    return out


STRUCTS = ctypes_structs()
Params = STRUCTS["ebp_params"]
State = STRUCTS["ebp_state"]
Prediction = STRUCTS["ebp_prediction"]
Output = STRUCTS["ebp_output"]
TimingResult = STRUCTS["ebt_result"]
TimingPlanner = STRUCTS["ebt_planner"]
TimingFollower = STRUCTS["ebt_follower"]


def _built_library() -> Path | None:
    newest = max(p.stat().st_mtime for p in SOURCES)
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = HERE / f"_ebplan_kernel{suffix}"
        if candidate.exists() and (candidate.stat().st_mtime >= newest or _built_from(candidate)):
            return candidate
    return None


def _built_from(library: Path) -> bool:
    """Whether setup.py built ``library`` from these sources (its ``.src-digest`` beside it): an
    installed wheel's files all carry the install time, in no particular order."""
    try:
        return library.with_name(library.name + ".src-digest").read_text().strip() == source_digest()
    except OSError:
        return False


def cache_dir() -> Path:
    """Where on-demand builds go: ``$EBPLAN_CACHE_DIR``, else ``~/.cache/ebplan``, else tmp."""
    env = os.environ.get("EBPLAN_CACHE_DIR")
    if env:
        return Path(env)
    home = Path.home() / ".cache" / "ebplan"
    try:
        home.mkdir(parents=True, exist_ok=True)
        return home
    except OSError:
        return Path(tempfile.gettempdir()) / "ebplan-cache"


def compile_kernel(out: Path, extra_flags: tuple[str, ...] = (), source: Path = SOURCE) -> Path:
    """Compiles ``kernel.c`` (or ``source``) and the ``timing.c`` beside it into the shared library
    ``out`` with the system C compiler."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise KernelBuildError("no C compiler found (set CC or install gcc) to build kernel.c")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(f".{os.getpid()}.tmp")
    files = [str(source.parent / name) if name != "kernel.c" else str(source) for name in C_FILES]
    cmd = [cc, *KERNEL_CFLAGS, *SHARED_LIBRARY_FLAGS, *extra_flags, *files, "-o", str(tmp), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise KernelBuildError(f"compiling {source} failed ({' '.join(cmd)}):\n{proc.stderr}")
    tmp.replace(out)  # atomic: concurrent processes never load a half-written file
    return out


def source_digest() -> str:
    """SHA-256 of the kernel sources (``layout.KERNEL_SOURCES``: kernel.c, timing.c, their headers)
    and flags, short form."""
    return layout.source_digest(HERE)


def _declare(lib: ctypes.CDLL) -> None:
    p, i32, d = c_void_p, c_int32, c_double
    pi32, pstr = ctypes.POINTER(c_int32), ctypes.POINTER(ctypes.c_char_p)
    signatures: dict[str, tuple[object, list[object]]] = {
        "ebp_version": (i32, []),
        "ebp_abi_field": (i32, [i32, i32, pstr, pi32, pi32]),
        "ebp_abi_constant": (i32, [i32, pstr, ctypes.POINTER(ctypes.c_int64)]),
        "ebp_check_params": (i32, [p]),
        "ebp_reset": (i32, [p, p, p, d]),
        "ebp_predict": (None, [p, p, d, i32, p]),
        "ebp_update": (i32, [p, p, p, d, i32, p]),
        "ebp_step": (i32, [p, p, d, p]),
        "ebp_path_eval": (None, [p, d, p, p, p]),
        "ebp_tick_energy": (d, [p, p]),
        "ebt_check_params": (i32, [p]),
        "ebt_work_doubles": (ctypes.c_int64, [p]),
        "ebt_follower_doubles": (ctypes.c_int64, [p]),
        "ebt_init": (i32, [p, p, p, ctypes.c_int64]),
        "ebt_follower_init": (i32, [p, p, p, ctypes.c_int64]),
        "ebt_reset": (i32, [p, p, p, d, p]),
        "ebt_step": (i32, [p, p, p, d, p]),
        "ebt_plan": (i32, [p, p, d, d, d, i32, i32, p]),
        "ebt_plan_nodes": (
            i32,
            [p, ctypes.POINTER(ctypes.POINTER(c_double)), ctypes.POINTER(ctypes.POINTER(c_double))],
        ),
        "ebt_plan_energy": (d, [p, p]),
        "ebt_power": (d, [p, d, d, d, p]),
    }
    for name, (res, args) in signatures.items():
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise KernelBuildError(f"the kernel library {lib._name} has no function {name}: it is stale") from None
        fn.restype = res
        fn.argtypes = args


def _library_fields(lib: ctypes.CDLL, struct_id: int) -> list[tuple[str, int, int]]:
    """(name, offset, size) of the struct itself (first) and of each field, from the library."""
    name, off, size = ctypes.c_char_p(), c_int32(), c_int32()
    out = []
    k = -1
    while lib.ebp_abi_field(struct_id, k, ctypes.byref(name), ctypes.byref(off), ctypes.byref(size)) == 0:
        out.append(((name.value or b"").decode(), off.value, size.value))
        k += 1
    return out


def _library_constants(lib: ctypes.CDLL) -> list[tuple[str, int]]:
    name, value = ctypes.c_char_p(), ctypes.c_int64()
    out: list[tuple[str, int]] = []
    while lib.ebp_abi_constant(len(out), ctypes.byref(name), ctypes.byref(value)) == 0:
        out.append(((name.value or b"").decode(), value.value))
    return out


def check_abi(lib: ctypes.CDLL, lay: Layout = LAYOUT, structs: dict[str, type[ctypes.Structure]] | None = None) -> None:
    """Compares the compiled library with ``lay`` and its ctypes ``structs``.

    Raises :class:`KernelBuildError` naming the first struct and field (or define) that differs.
    """
    structs = ctypes_structs(lay) if structs is None else structs
    where = f"the compiled kernel ({lib._name})"
    fix = (
        "regenerate with `python -m controller.planner.abigen --write` and rebuild "
        "(`./scripts/setup`, or delete the stale library)"
    )
    version = lib.ebp_version()
    if version != lay.version:
        raise KernelBuildError(f"kernel version: {where} is version {version}, layout.py says {lay.version}; {fix}")
    for sid, s in enumerate(lay.structs):
        have = _library_fields(lib, sid)
        if not have:
            raise KernelBuildError(f"{s.name}: {where} has no struct number {sid}; {fix}")
        cs = structs[s.name]
        if have[0][0] != s.name:
            raise KernelBuildError(f"{s.name}: struct number {sid} of {where} is {have[0][0]}; {fix}")
        for k, f in enumerate(s.fields):
            if k + 1 >= len(have):
                raise KernelBuildError(
                    f"{s.name}.{f.name}: missing from {where} (it has {len(have) - 1} fields); {fix}"
                )
            name, off, size = have[k + 1]
            desc = getattr(cs, f.name)
            if name != f.name:
                raise KernelBuildError(f"{s.name}.{f.name}: field {k} of {s.name} is {name!r} in {where}; {fix}")
            if (off, size) != (desc.offset, desc.size):
                raise KernelBuildError(
                    f"{s.name}.{f.name}: {where} has offset {off}, size {size}; layout.py (ctypes) has "
                    f"offset {desc.offset}, size {desc.size}; {fix}"
                )
        if len(have) - 1 > len(s.fields):
            extra = have[len(s.fields) + 1][0]
            raise KernelBuildError(f"{s.name}.{extra}: in {where} but not in layout.py; {fix}")
        if have[0][2] != ctypes.sizeof(cs):
            raise KernelBuildError(
                f"{s.name}: {where} is {have[0][2]} bytes, layout.py (ctypes) {ctypes.sizeof(cs)}; {fix}"
            )
    have_c = dict(_library_constants(lib))
    for name, value in lay.all_constants():
        if name not in have_c:
            raise KernelBuildError(f"{name}: not defined in {where}; {fix}")
        if have_c[name] != value:
            raise KernelBuildError(f"{name}: {where} has {have_c[name]}, layout.py {value}; {fix}")
    extra_c = sorted(set(have_c) - {n for n, _ in lay.all_constants()})
    if extra_c:
        raise KernelBuildError(f"{extra_c[0]}: defined in {where} but not in layout.py; {fix}")


def load(path: Path) -> ctypes.CDLL:
    """Loads the kernel library at ``path``, declares its functions and checks its ABI."""
    lib = ctypes.CDLL(str(path))
    _declare(lib)
    check_abi(lib, LAYOUT, STRUCTS)
    return lib


@lru_cache(maxsize=1)
def library() -> ctypes.CDLL:
    """The loaded kernel with its function signatures declared; its ABI is checked.

    The install-time build is used when it is newer than every source and passes the ABI check
    (else it is stale: the sources are compiled on demand, and that build must pass the check)."""
    built = _built_library()
    if built is not None:
        try:
            return load(built)
        except KernelBuildError:
            pass
    path = cache_dir() / f"ebplan_kernel_{source_digest()}.so"
    if not path.exists():
        compile_kernel(path)
    return load(path)
