"""SDO transfers of the EPOS2 driver: one canopen ``RemoteNode`` per axis, one lock per node.

canopen's ``SdoClient`` is blocking and not thread-safe (two threads on one node lose transfers),
so every transfer of a node holds that node's lock; the driver calls these from worker threads
(:func:`asyncio.to_thread`), never from the event loop. canopen's and python-can's exceptions
become the driver's own, naming the axis, the node and the object: an abort
(:class:`~drivers.errors.SdoAbortError` with its code), no answer
(:class:`~drivers.errors.DriveTimeoutError`), a bus that cannot send
(:class:`~drivers.errors.BusError`), a value that does not fit or reads back wrong
(:class:`~drivers.errors.DriveConfigError`).
"""

from __future__ import annotations

import logging
import struct
import threading
from collections.abc import Sequence

import can
import canopen

from drivers import od
from drivers.epos2.setup import Check, Log, Write
from drivers.errors import BusError, DriveConfigError, DriveTimeoutError, SdoAbortError, cause_text

logger = logging.getLogger("drivers.epos2")


class SdoPort:
    """The SDO clients of the axes of one network.

    :param node_ids: node id of every axis, in axis order.
    """

    def __init__(self, node_ids: Sequence[int]) -> None:
        self.node_ids = tuple(node_ids)
        self._nodes: dict[int, canopen.RemoteNode] = {}
        self._locks = [threading.Lock() for _ in self.node_ids]

    def attach(self, axis: int, node: canopen.RemoteNode) -> None:
        """The canopen node of ``axis`` (added to the network by the driver)."""
        self._nodes[axis] = node

    def _what(self, axis: int) -> str:
        return f"axis {axis} (node {self.node_ids[axis]})"

    def write(self, axis: int, entry: od.Entry, value: int) -> None:
        """SDO download of ``value`` to ``entry`` on ``axis``."""
        node = self._nodes[axis]
        try:
            data = entry.encode(value)
        except struct.error as exc:
            raise DriveConfigError(f"{self._what(axis)}: {value} does not fit {entry}") from exc
        with self._locks[axis]:
            try:
                node.sdo.download(entry.index, entry.subindex, data)
            except canopen.SdoAbortedError as exc:
                raise SdoAbortError(
                    axis, self.node_ids[axis], entry.index, entry.subindex, exc.code, entry.name
                ) from exc
            except canopen.SdoCommunicationError as exc:
                raise DriveTimeoutError(f"{self._what(axis)}: SDO write {entry} got no answer: {exc}", axis) from exc
            except (can.CanError, OSError) as exc:
                raise BusError(f"axis {axis}: cannot send SDO: {cause_text(exc)}") from exc

    def read(self, axis: int, entry: od.Entry) -> int:
        """SDO upload of ``entry`` from ``axis``."""
        node = self._nodes[axis]
        with self._locks[axis]:
            try:
                data = node.sdo.upload(entry.index, entry.subindex)
            except canopen.SdoAbortedError as exc:
                raise SdoAbortError(
                    axis, self.node_ids[axis], entry.index, entry.subindex, exc.code, entry.name
                ) from exc
            except canopen.SdoCommunicationError as exc:
                raise DriveTimeoutError(f"{self._what(axis)}: SDO read {entry} got no answer: {exc}", axis) from exc
            except (can.CanError, OSError) as exc:
                raise BusError(f"axis {axis}: cannot send SDO: {cause_text(exc)}") from exc
        if len(data) != entry.size:
            raise DriveConfigError(f"{self._what(axis)}: {entry} returned {len(data)} bytes, expected {entry.size}")
        return entry.decode(data)

    def run(self, axis: int, steps: Sequence[Write | Check | Log]) -> None:
        """Run SDO steps on ``axis`` in order: writes, checks (a value read back that the step does
        not accept raises :class:`DriveConfigError` naming it), logged reads."""
        for step in steps:
            if isinstance(step, Write):
                self.write(axis, step.entry, step.value)
            elif isinstance(step, Check):
                value = self.read(axis, step.entry)
                if not step.accepts(value):
                    raise DriveConfigError(f"{self._what(axis)}: {step.refusal(value)}")
            else:
                value = self.read(axis, step.entry)
                logger.info("%s: %s = %s", self._what(axis), step.entry, format(value, step.fmt))
