"""Simulated maxon EPOS2 drives on a python-can bus (canopen ``LocalNode`` + device logic).

- :mod:`~sim.devices.epos2.od` — the object dictionary of one drive (the project's EDS) and the strict SDO
  server that refuses what a real EPOS2 refuses;
- :mod:`~sim.devices.epos2.device` — one simulated drive (:class:`SimEpos2`): SDO server, PDOs,
  NMT, CiA 402 device, PVM profile generator, heartbeat consumer, fault reaction;
- :mod:`~sim.devices.epos2.homing` — Homing Mode: a home switch and index pulses on the motor;
- :mod:`~sim.devices.epos2.drive_set` — drives sharing a bus, a physics thread and a plant
  (:class:`SimEpos2Set`);
- ``python -m sim.devices.epos2`` (:mod:`sim.devices.epos2.__main__`) — the same as a process.
"""

from sim.devices.epos2.device import SimAxisConfig, SimEpos2
from sim.devices.epos2.drive_set import SimEpos2Set
from sim.devices.epos2.homing import HomeReference
from sim.devices.epos2.od import build_object_dictionary

__all__ = ["HomeReference", "SimAxisConfig", "SimEpos2", "SimEpos2Set", "build_object_dictionary"]
