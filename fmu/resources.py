"""The planner FMU's ``resources/``: ``params.txt`` (every key of the kernel's parameter block,
controller/planner/layout.py; doubles as C99 hexadecimal floats, exact through ``strtod``) and one
raw little-endian float64 file per table of the layout the planner has."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from controller.planner import Timing
from controller.planner.layout import LAYOUT

from .errors import FmuBuildError


def _key_value(ctype: str, value: float) -> str:
    return str(int(value)) if ctype == "int32_t" else float(value).hex()


def params_text(planner: Timing, budget0: float) -> str:
    """``resources/params.txt``: every key of layout.py (docs/kernel-abi.md), doubles as exact hex floats."""
    block = planner.kernel_block()
    lines = ["# ebplan planner parameter block (ebp_params, docs/kernel-abi.md); doubles are C99 hex floats"]
    for pk in LAYOUT.param_keys():
        value = block.params[pk.path]
        if isinstance(value, tuple):  # one key per element: ad0 ... ad8
            value = value[pk.index or 0]
        lines.append(f"{pk.key} {_key_value(pk.field.ctype, value)}")
    meta: dict[str, float] = {
        "kernel_version": block.kernel_version,
        "little_endian": 1,
        "v0": block.v,
        "budget": budget0,
    }
    meta.update({f"has_{name}": int(arr is not None) for name, arr in block.tables.items()})
    for mk in LAYOUT.meta_keys():
        if mk.name not in meta:
            raise FmuBuildError(f"params.txt key {mk.name!r} of layout.py has no value in fmu/build.py")
        lines.append(f"{mk.name} {_key_value(mk.ctype, meta[mk.name])}")
    return "\n".join(lines) + "\n"


def _f64(a: npt.NDArray[np.float64]) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def resources(planner: Timing, budget0: float) -> dict[str, bytes]:
    """The resource files, by name: params.txt and one ``.f64`` per table of layout.py present."""
    block = planner.kernel_block()
    ints = {k: v for k, v in block.params.items() if isinstance(v, int)}
    res = {"params.txt": params_text(planner, budget0).encode()}
    for f, table in LAYOUT.tables():
        arr = block.tables[f.name]
        if arr is None:
            if not table.optional:
                raise FmuBuildError(f"the planner has no {f.name} table")
            continue
        shape = LAYOUT.table_shape(f.name, ints)
        if arr.shape != shape:
            raise FmuBuildError(f"table {f.name} has shape {arr.shape}, the FMU loads {shape}")
        res[table.resource] = _f64(arr)
    return res
