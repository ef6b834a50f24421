"""A simulated EPOS2 and a bare SDO client on one in-process virtual bus (the strictness tests)."""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Iterator
from dataclasses import dataclass

import canopen

from drivers.bus import BusSpec, open_bus
from sim.devices.epos2 import SimAxisConfig, SimEpos2, SimEpos2Set


@dataclass
class SdoRig:
    """One simulated drive and a canopen client of it."""

    sim: SimEpos2Set
    drive: SimEpos2
    client: canopen.Network
    node: canopen.RemoteNode

    def abort_of(self, index: int, sub: int, data: bytes | None = None) -> int:
        """0 when the transfer succeeds, else the abort code the drive sent (``data`` None: an upload)."""
        try:
            if data is None:
                self.node.sdo.upload(index, sub)
            else:
                self.node.sdo.download(index, sub, data)
        except canopen.SdoAbortedError as exc:
            return int(exc.code)
        return 0

    def write(self, index: int, sub: int, fmt: str, value: int) -> None:
        """A download that must be accepted."""
        code = self.abort_of(index, sub, struct.pack("<" + fmt, value))
        assert code == 0, f"0x{index:04X}:{sub:02X} := {value:#x} refused with 0x{code:08X}"

    def read(self, index: int, sub: int = 0) -> bytes:
        """The bytes an upload returns."""
        return bytes(self.node.sdo.upload(index, sub))

    def nmt(self, command: int) -> None:
        """An NMT command to the drive."""
        assert self.node.id is not None  # canopen: None only for a node whose id comes from its EDS
        self.client.send_message(0, bytes([command, self.node.id]))


@contextlib.contextmanager
def sdo_rig(channel: str, axis: SimAxisConfig | None = None) -> Iterator[SdoRig]:
    """A simulated EPOS2 (default node 1, a 70/10) in PRE-OPERATIONAL and an SDO client, on the
    virtual channel ``channel``; both buses shut down on exit."""
    axis = axis or SimAxisConfig(1)
    spec = BusSpec(interface="virtual", channel=channel)
    sim = SimEpos2Set(open_bus(spec), [axis])
    sim.start()
    client = canopen.Network(open_bus(spec))
    client.NOTIFIER_CYCLE = 0.02  # the receive thread ends within a cycle of disconnect()
    client.NOTIFIER_SHUTDOWN_TIMEOUT = 0.2
    try:
        client.connect()
        od = canopen.ObjectDictionary()  # type: ignore[no-untyped-call]  # canopen leaves its __init__ unannotated
        node = canopen.RemoteNode(axis.node_id, od)
        client.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = 0.5
        yield SdoRig(sim, sim.drive(axis.node_id), client, node)
    finally:
        client.disconnect()
        sim.stop()
