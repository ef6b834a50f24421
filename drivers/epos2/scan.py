"""Who is on the bus: a commissioning scan for EPOS2 drives (``ebplan drives scan``).

:func:`scan` listens first, like the driver's start-up (another master — what only a master sends,
:mod:`~drivers.epos2.watch` — refuses the scan: resetting its drives would stop its robot), then sends NMT *reset
communication* to all nodes (unless ``reset=False``): every CANopen node answers with its
boot-up frame (0x700 + id, data 00), whatever heartbeat it has stored (an EPOS2 fresh from the
factory sends none). Then, for every node heard (boot-up or heartbeat), it reads the identity by
SDO: vendor, product code (the EPOS2 model, :mod:`~drivers.epos2.models`), revision (firmware =
revision >> 16), serial number, software and hardware version (0x2003:01/:02). Resetting
communication leaves the drives' power stages and stored settings alone (0x1000..0x1FFF are
restored from their stored values); no drive is enabled.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import cast

import can
import canopen

from drivers import od
from drivers.epos2.models import MODELS, VENDOR_ID, is_epos2
from drivers.epos2.watch import MasterWatch, describe_masters
from drivers.errors import BusError, OtherMasterError

_IDENTITY = (
    ("vendor_id", od.VENDOR_ID),
    ("product_code", od.PRODUCT_CODE),
    ("revision", od.REVISION_NUMBER),
    ("serial", od.Entry(0x1018, 4, "I", "serial number")),
    ("software_version", od.Entry(0x2003, 1, "H", "software version")),
    ("hardware_version", od.Entry(0x2003, 2, "H", "hardware version")),
)


@dataclass
class NodeInfo:
    """One node heard on the bus, and what its identity objects read (None: no answer)."""

    node_id: int
    booted: bool = False  #: sent a boot-up frame
    heartbeat_state: int | None = None  #: NMT state of its last heartbeat
    vendor_id: int | None = None
    product_code: int | None = None
    revision: int | None = None
    serial: int | None = None
    software_version: int | None = None
    hardware_version: int | None = None
    errors: list[str] = field(default_factory=list)

    @property
    def model(self) -> str | None:
        """The EPOS2 model its product code names (``models.toml``), or None."""
        for m in MODELS.values():
            if m.product_code is not None and m.product_code == self.product_code:
                return m.name
        return None

    def describe(self) -> str:
        """``node 1: maxon EPOS2 70/10 (product 0x64200000), firmware 0x2126, hardware 0x6420, serial 1``."""
        if self.vendor_id is None:
            return f"node {self.node_id}: no SDO answer ({'; '.join(self.errors) or 'silent'})"
        vendor = "maxon" if self.vendor_id == VENDOR_ID else f"vendor 0x{self.vendor_id:08X}"
        pc = self.product_code or 0
        kind = (
            f"EPOS2 {self.model}"
            if self.model
            else "EPOS2 (model not in models.toml)"
            if is_epos2(pc)
            else "not an EPOS2"
        )
        fw = f"0x{(self.revision or 0) >> 16:04X}"
        hw = "?" if self.hardware_version is None else f"0x{self.hardware_version:04X}"
        return (
            f"node {self.node_id}: {vendor} {kind} (product 0x{pc:08X}), firmware {fw}, hardware {hw}, "
            f"serial {self.serial}"
        )


class _Heard(can.Listener):
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.nodes: dict[int, NodeInfo] = {}
        self.active = False

    def on_message_received(self, msg: can.Message) -> None:
        cob = msg.arbitration_id
        if not self.active or msg.is_error_frame or msg.is_extended_id or len(msg.data) != 1:
            return
        if od.HEARTBEAT_BASE < cob <= od.HEARTBEAT_BASE + 0x7F:
            node = cob - od.HEARTBEAT_BASE
            with self.lock:
                info = self.nodes.setdefault(node, NodeInfo(node))
                state = msg.data[0] & 0x7F
                if state == od.NMT_STATE_BOOTUP:
                    info.booted = True
                else:
                    info.heartbeat_state = state

    def stop(self) -> None:
        """Nothing to release."""


def scan(
    bus: can.BusABC,
    *,
    listen_s: float = 1.0,
    master_listen_s: float = 0.3,
    reset: bool = True,
    host_node_id: int = 0x7F,
    sdo_timeout_s: float = 0.3,
) -> list[NodeInfo]:
    """The nodes on ``bus`` by node id (module docstring; blocking, seconds); takes the bus and shuts it down.

    Raises :class:`~drivers.errors.OtherMasterError` if another master is heard first,
    :class:`~drivers.errors.BusError` if a frame cannot be sent.
    """
    net = canopen.Network(bus)
    net.NOTIFIER_CYCLE = 0.05
    net.NOTIFIER_SHUTDOWN_TIMEOUT = 0.5
    heard, watch = _Heard(), MasterWatch([], host_node_id)
    cast("list[can.Listener]", net.listeners).extend([heard, watch])
    connected = time.monotonic()
    net.connect()
    try:
        if master_listen_s > 0:
            time.sleep(master_listen_s)
            masters = watch.heard(connected)
            if masters:
                raise OtherMasterError(
                    f"another CANopen master is on the bus: {describe_masters(masters, time.monotonic())}: not "
                    "scanning (a reset would stop its drives)",
                    masters,
                )
        heard.active = True
        if reset:
            try:
                net.send_message(od.NMT_COB, bytes([od.NMT_RESET_COMMUNICATION, 0]))
            except (can.CanError, OSError) as exc:
                raise BusError(f"cannot send NMT reset communication: {exc}") from exc
        time.sleep(listen_s)
        heard.active = False
        with heard.lock:
            nodes = [heard.nodes[k] for k in sorted(heard.nodes)]
        for info in nodes:
            node = canopen.RemoteNode(info.node_id, canopen.ObjectDictionary())
            net.add_node(node)
            node.sdo.RESPONSE_TIMEOUT = sdo_timeout_s
            for name, entry in _IDENTITY:
                try:
                    data = node.sdo.upload(entry.index, entry.subindex)
                    setattr(info, name, entry.decode(bytes(data[: entry.size])))
                except canopen.SdoAbortedError as exc:
                    info.errors.append(f"{entry}: abort 0x{exc.code:08X}")
                except canopen.SdoCommunicationError:
                    info.errors.append(f"{entry}: no answer")
                    if info.vendor_id is None:
                        break
        return nodes
    finally:
        net.disconnect()
