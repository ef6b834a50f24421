"""Export a planner (either timing, :class:`~controller.planner.Timing`) as a native FMI 2.0
Co-Simulation FMU.

The FMU runs the planner's own C kernel (``controller/planner/kernel.c`` and ``timing.c``,
compiled into the FMU's binary beside the FMI plumbing ``fmu/c/fmi2_common.c`` and the planner's
model ``fmu/c/planner_model.c``) on the tables the Python planner built:

- ``resources/path.f64``  the path table, C order (G, 4, n): f, f', f'', f''' per node
- ``resources/phi.f64``   Φ_j, (M + 1, 9) row-major; ``resources/gamma.f64`` Γ_j, (M + 1, 3)
- ``resources/dyn.f64``, ``resources/copper.f64``, ``resources/coulomb.f64``  full-dynamics
  tables (energy model "dynamic")
- ``resources/params.txt`` the kernel's parameter block, ``key value`` lines, doubles as C99
  hexadecimal floats (exact round trip through ``strtod``)

The keys and tables are those of ``controller/planner/layout.py`` (docs/kernel-abi.md): the
builder writes them from ``Planner.kernel_block()`` (``fmu/resources.py``), and the FMU's loader
iterates the same list (``fmu/c/ebp_params_keys.h``, generated), rejecting an unknown or missing
key. The FMU's variables come from the same layout (``fmu/variables.py``) into both
``modelDescription.xml`` (``fmu/model_description.py``) and the binary's ``fmu_variables.h``;
compiling and packing is ``fmu/binary.py``'s, the named scenarios ``fmu/scenarios.py``'s.

All ``.f64`` files are raw little-endian IEEE float64.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from controller.planner import Timing, kernel_sources

from .binary import CFLAGS, HERE, common_sources, fmi_headers_dir, guid_of, write_fmu
from .errors import FmuBuildError
from .model_description import HOLD_TICKS, default_experiment, model_xml
from .resources import params_text, resources
from .scenarios import SCENARIOS, MeterSpec, from_scenario_file, meter_for, planner_for
from .variables import PLANNER_VECTORS, planner_variables, variables_header

MODEL = HERE / "c" / "planner_model.c"
KEYS_HEADER = HERE / "c" / "ebp_params_keys.h"  # generated from layout.py
#: the planner FMU's C sources beside the FMI plumbing (fmu/binary.py: COMMON_SOURCES)
PLANNER_SOURCES = ("kernel.c", "timing.c", "planner_model.c")


def model_description(planner: Timing, model_name: str, guid: str, budget0: float, description: str) -> bytes:
    """The modelDescription.xml of the planner FMU."""
    block = planner.kernel_block()
    exp = default_experiment(planner, budget0)
    return model_xml(
        model_name,
        guid,
        description,
        planner_variables(planner, budget0),
        step_size=block.float_param("dt"),
        variable_step=False,
        source_files=(*PLANNER_SOURCES, "fmi2_common.c"),
        tool=f"ebplan fmu build (kernel {block.kernel_digest})",
        stop_time=exp.stop_time,
    )


def variables_source(planner: Timing, guid: str, model_name: str) -> str:
    """The planner FMU's ``fmu_variables.h``: its GUID, value references and variable table,
    and its dimension ``EBP_FMU_DIM`` (the loader checks params.txt against it)."""
    return variables_header(
        planner_variables(planner, 0.0), guid, model_name, PLANNER_VECTORS, {"EBP_FMU_DIM": str(planner.dim)}
    )


def planner_sources() -> dict[str, bytes]:
    """The planner FMU's own C sources by file name (the FMI plumbing's are added by write_fmu)."""
    return {**kernel_sources(), MODEL.name: MODEL.read_bytes(), KEYS_HEADER.name: KEYS_HEADER.read_bytes()}


def planner_guid(model_name: str, res: dict[str, bytes]) -> str:
    """The GUID of a planner FMU: a digest of its model name, every C source it is compiled from
    (this install's) and its resources, so the same planner built by the same ebplan gets the same
    GUID and anything else another (``fmu/check.py`` compares an FMU with a scenario by it)."""
    named = {**common_sources(), **planner_sources()}
    return guid_of(iter([model_name.encode(), *(named[k] for k in sorted(named)), *(res[k] for k in sorted(res))]))


def build_fmu(
    planner: Timing,
    out_path: str | os.PathLike[str],
    model_name: str = "EbplanPlanner",
    budget0: float = 0.0,
    description: str = "ebplan energy-budget trajectory planner (RHPC-Newton)",
) -> Path:
    """Writes the planner FMU to ``out_path`` and returns its path.

    Args:
        planner: a constructed planner; its tables, parameter block and current ``v`` (as ``v0``)
            are exported. Build it fresh (not mid-run).
        out_path: the ``.fmu`` file to write.
        model_name: modelName and modelIdentifier (binary name): a C identifier.
        budget0: start value of the ``budget`` input.
    """
    if not model_name.isidentifier() or not model_name.isascii():
        raise FmuBuildError(f"model_name must be an ASCII C identifier, got {model_name!r}")
    if not math.isfinite(budget0):
        raise FmuBuildError(f"budget0 must be finite, got {budget0}")
    res = resources(planner, budget0)
    sources = planner_sources()
    guid = planner_guid(model_name, res)
    xml = model_description(planner, model_name, guid, budget0, description)
    sources["fmu_variables.h"] = variables_source(planner, guid, model_name).encode()
    return write_fmu(Path(out_path), model_name, xml, sources, res)


__all__ = [
    "CFLAGS",
    "HERE",
    "HOLD_TICKS",
    "SCENARIOS",
    "FmuBuildError",
    "MeterSpec",
    "build_fmu",
    "default_experiment",
    "fmi_headers_dir",
    "from_scenario_file",
    "meter_for",
    "model_description",
    "params_text",
    "planner_for",
    "planner_guid",
    "planner_sources",
    "variables_source",
]
