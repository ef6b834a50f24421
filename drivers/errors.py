"""Typed errors at the drive boundary.

Everything the drivers raise derives from :class:`DriveError`; the service turns any of them
into a quick stop and FAULT (``style.md`` §5). Protocol codes are attributes, names end in
``Error``, and foreign exceptions (canopen, python-can) are chained with ``raise … from``.

Hierarchy::

    DriveError
    ├── BusError                  the CAN bus could not be opened or written
    │   └── OtherMasterError      another CANopen master (NMT, SYNC, PDO, SDO, heartbeat) is on the bus
    ├── DriveConfigError          a configuration the drive or the bus cannot take
    ├── SdoAbortError             the drive answered an SDO with an abort code
    ├── DriveTimeoutError         no answer in time (SDO, boot-up, state change)
    │   └── DriveLostError        a drive's heartbeat stopped or changed state unasked
    ├── DriveFaultError           a drive is in FAULT (EMCY code and text)
    ├── DriveCommandError         the host asked for something invalid (e.g. NaN velocity)
    └── HomingError               homing did not attain the home position (statusword bit 13)
        └── HomingTimeoutError    ... within the axis's homing timeout (halted)
"""

from __future__ import annotations

from typing import Final

from drivers.od import emcy_text
from drivers.status import ForeignTraffic

#: SDO abort codes (CiA 301 Table 22 and maxon additions) → meaning.
SDO_ABORT_TEXT: Final[dict[int, str]] = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO protocol timed out",
    0x05040001: "command specifier not valid or unknown",
    0x05040002: "invalid block size",
    0x05040003: "invalid sequence number",
    0x05040004: "CRC error",
    0x05040005: "out of memory",
    0x06010000: "unsupported access to an object",
    0x06010001: "attempt to read a write-only object",
    0x06010002: "attempt to write a read-only object",
    0x06020000: "object does not exist in the object dictionary",
    0x06040041: "object cannot be mapped to the PDO",
    0x06040042: "number and length of mapped objects exceed PDO length",
    0x06040043: "general parameter incompatibility",
    0x06040047: "general internal incompatibility in the device",
    0x06060000: "access failed due to a hardware error",
    0x06070010: "data type does not match, length of service parameter does not match",
    0x06070012: "data type does not match, length of service parameter too high",
    0x06070013: "data type does not match, length of service parameter too low",
    0x06090011: "subindex does not exist",
    0x06090030: "value range of parameter exceeded",
    0x06090031: "value of parameter written too high",
    0x06090032: "value of parameter written too low",
    0x06090036: "maximum value is less than minimum value",
    0x060A0023: "resource not available",
    0x08000000: "general error",
    0x08000020: "data cannot be transferred or stored to the application",
    0x08000021: "data cannot be transferred or stored because of local control",
    0x08000022: "data cannot be transferred or stored because of the present device state",
    0x08000023: "object dictionary dynamic generation failed or no object dictionary",
    0x0F00FFC0: "device is in wrong NMT state (maxon)",
    0x0F00FFBF: "illegal command (maxon)",
    0x0F00FFBE: "password is wrong (maxon)",
    0x0F00FFBC: "device is not in service mode (maxon)",
    0x0F00FFB9: "error CAN id (maxon)",
}


def sdo_abort_text(code: int) -> str:
    """Meaning of an SDO abort code."""
    return SDO_ABORT_TEXT.get(code, "unknown abort code")


class DriveError(Exception):
    """Base of every error raised at the drive boundary."""


class BusError(DriveError):
    """The CAN bus could not be opened, or a frame could not be sent."""


class OtherMasterError(BusError):
    """Another master is on the bus (frames only a master sends, from another process or host):
    taking it too would reset and command the other master's drives, and it ours.

    :attr:`traffic` holds what was heard: per COB-ID its kind, count and first/last time."""

    def __init__(self, message: str, traffic: tuple[ForeignTraffic, ...] = ()) -> None:
        super().__init__(message)
        self.traffic = traffic


class DriveConfigError(DriveError):
    """A configuration that the drives or the bus cannot take."""


class SdoAbortError(DriveError):
    """The drive aborted an SDO transfer; names the axis, the object and the abort code."""

    def __init__(self, axis: int, node_id: int, index: int, subindex: int, code: int, what: str = "") -> None:
        self.axis, self.node_id = axis, node_id
        self.index, self.subindex, self.code = index, subindex, code
        self.meaning = sdo_abort_text(code)
        name = f" ({what})" if what else ""
        super().__init__(
            f"axis {axis} (node {node_id}): SDO abort 0x{code:08X} ({self.meaning}) "
            f"on object 0x{index:04X}:{subindex:02X}{name}"
        )


class DriveTimeoutError(DriveError):
    """No answer in time: SDO response, boot-up, TPDO or CiA 402 state change."""

    def __init__(self, message: str, axis: int | None = None) -> None:
        super().__init__(message)
        self.axis = axis


class DriveLostError(DriveTimeoutError):
    """A drive stopped sending heartbeats, rebooted or left NMT OPERATIONAL unasked."""


class DriveFaultError(DriveError):
    """A drive is in FAULT; carries the axis, node id, EMCY code, register and text."""

    def __init__(self, axis: int, node_id: int, code: int, register: int = 0) -> None:
        self.axis, self.node_id, self.code, self.register = axis, node_id, code, register
        self.text = emcy_text(code) if code else "fault without EMCY"
        super().__init__(
            f"axis {axis} (node {node_id}): drive fault EMCY 0x{code:04X} ({self.text}), "
            f"error register 0x{register:02X}"
        )


class DriveCommandError(DriveError):
    """The host asked for something invalid (non-finite velocity, wrong array length)."""


class HomingError(DriveError):
    """Homing of an axis failed: the drive reported a homing error (statusword bit 13), or (subclass
    :class:`HomingTimeoutError`) the home position was not attained in time. The axis was halted."""

    def __init__(self, axis: int, node_id: int, method: int, reason: str) -> None:
        self.axis, self.node_id, self.method, self.reason = axis, node_id, method, reason
        super().__init__(f"axis {axis} (node {node_id}): homing (method {method}) failed: {reason}")


class HomingTimeoutError(HomingError):
    """The home position was not attained within the axis's homing timeout."""


def cause_text(exc: BaseException) -> str:
    """The root cause of a chained bus exception, as ``Type: first line`` (python-can puts a whole
    traceback into some of its messages)."""
    root = exc
    while root.__cause__ is not None:
        root = root.__cause__
    text = str(root).split("  Traceback")[0].strip()
    text = text.splitlines()[0] if text else ""
    return f"{type(root).__name__}: {text}" if text else type(root).__name__
