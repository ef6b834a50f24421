"""Driver of N maxon EPOS2 drives over CANopen in Profile Velocity Mode (one job per module).

- :mod:`~drivers.epos2.config` — :class:`AxisConfig`, :class:`Epos2Config`, :class:`HomingConfig` and their checks;
- :mod:`~drivers.epos2.joints` — motor ↔ joint coordinates: sign, zero offset, gear, encoder (the one place);
- :mod:`~drivers.epos2.homing` — the cycles of the EPOS2's Homing Mode;
- :mod:`~drivers.epos2.models` — the supported EPOS2 models: identity, motor-limit ranges;
- :mod:`~drivers.epos2.setup` — the start-up SDO plan of one axis, as data;
- :mod:`~drivers.epos2.rx` — the receive thread's state, TPDO/heartbeat/EMCY parsing, :class:`Feedback`;
- :mod:`~drivers.epos2.supervision` — fault classification of the control tick (pure);
- :mod:`~drivers.epos2.sequences` — CiA 402 sequences: enable, disable, fault reset;
- :mod:`~drivers.epos2.axes` — :class:`Epos2Axes`, which composes them around canopen;
- ``epos2.eds`` — the device description (CiA 306) of the EPOS2, loaded by :mod:`~drivers.epos2.eds`
  for the simulated drive, the tests and ``docs/epos2-objects.md`` (:mod:`~drivers.epos2.eds_table`).

Usage and the control tick: see :mod:`drivers.epos2.axes`. :class:`Epos2Axes` and :class:`Feedback`
(and with them canopen, python-can, numpy) are imported on first use, so that the configuration can check values against
:mod:`~drivers.epos2.models` without loading the CAN stack.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from drivers.epos2.config import AxisConfig, Epos2Config, HomingConfig

if TYPE_CHECKING:
    from drivers.epos2.axes import Epos2Axes, rpm_from_rad_s
    from drivers.epos2.rx import Feedback

__all__ = [
    "AxisConfig",
    "Epos2Axes",
    "Epos2Config",
    "Feedback",
    "HomingConfig",
    "rpm_from_rad_s",
]


_LAZY = {"Epos2Axes": "axes", "rpm_from_rad_s": "axes", "Feedback": "rx"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"drivers.epos2.{module}"), name)
