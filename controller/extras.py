"""Optional dependencies (the extras of pyproject.toml), imported lazily.

The service needs only the runtime dependencies; plotting, FMU validation and co-simulation, and
the benchmarks' optimizers are extras. Every module that uses one imports it through
:func:`require`, which turns a missing package into :class:`MissingExtraError`, a one-line message
naming the extra to install; ``ebplan`` prints that line and exits 2 (controller/cli.py).
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: the extra that provides each optional top-level module
EXTRA_OF = {
    "matplotlib": "plot",
    "fmpy": "fmu",
    "cvxpy": "bench",
    "clarabel": "bench",
    "toppra": "bench",
    "copp_py": "bench",
    "foxglove": "view",
}


class MissingExtraError(ImportError):
    """An optional dependency is not installed; ``str()`` is the one line to show the user."""

    def __init__(self, module: str, purpose: str, missing: str | None = None) -> None:
        top = module.partition(".")[0]
        self.module = module
        self.extra = EXTRA_OF[top]
        what = f"{top}, which is not installed"
        if missing not in (None, top):
            what = f"{top}, whose dependency {missing} is missing"
        super().__init__(f"{purpose} needs {what}: pip install 'ebplan[{self.extra}]'", name=top)


def require(module: str, purpose: str) -> ModuleType:
    """Imports ``module`` (a module of an extra's package), else raises :class:`MissingExtraError`.

    Args:
        module: e.g. ``"matplotlib.pyplot"`` or ``"fmpy.validation"``.
        purpose: what needs it, the start of the message (``"ebplan plot"``).
    """
    top = module.partition(".")[0]
    if top not in EXTRA_OF:
        raise ValueError(f"{top} is not an optional dependency (known: {', '.join(sorted(EXTRA_OF))})")
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = (exc.name or top).partition(".")[0]
        raise MissingExtraError(module, purpose, missing) from None
