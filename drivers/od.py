"""EPOS2 object dictionary entries, PDO layout and EMCY texts (pure data, no I/O).

Every entry used by the driver (:mod:`drivers.epos2`) and by the simulated drive
(:mod:`sim.devices.epos2`) is an :class:`Entry`: index, subindex, a :mod:`struct` format
code giving its CANopen data type, and a name for error messages. Units are the EPOS2's own
(rpm and rpm/s at the motor shaft, quadcounts, mA), see ``docs/epos2-canopen.md`` §1.
The device description ``drivers/epos2/epos2.eds`` is the reference: a test holds every entry
here against it (existence, size, signedness, access, PDO mappability).

The PDO layout is the one of the notes' recommendations (§6), written at every start in
PRE-OPERATIONAL:

========  ==========================  =====  ============
PDO       content                     size   trans. type
========  ==========================  =====  ============
RxPDO1    0x6040 + 0x60FF             6 B    255
TxPDO1    0x6041 + 0x2028             6 B    1 (on SYNC)
TxPDO2    0x6064 + 0x2027             6 B    1 (on SYNC)
========  ==========================  =====  ============
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Final


@dataclass(frozen=True, slots=True)
class Entry:
    """One object dictionary entry: ``index:subindex`` with its :mod:`struct` type code."""

    index: int
    subindex: int
    fmt: str  #: struct code, little endian implied: b B h H i I
    name: str

    @property
    def size(self) -> int:
        """Size of the value in bytes."""
        return struct.calcsize("<" + self.fmt)

    @property
    def bits(self) -> int:
        """Size of the value in bits (as in a PDO mapping entry)."""
        return 8 * self.size

    def encode(self, value: int) -> bytes:
        """Little-endian bytes of ``value``; :class:`struct.error` when out of the type range."""
        return struct.pack("<" + self.fmt, value)

    def decode(self, data: bytes) -> int:
        """Integer value of little-endian ``data``."""
        return int(struct.unpack("<" + self.fmt, data)[0])

    def mapping(self) -> int:
        """PDO mapping entry ``(index << 16) | (subindex << 8) | bits``."""
        return (self.index << 16) | (self.subindex << 8) | self.bits

    def __str__(self) -> str:
        return f"0x{self.index:04X}:{self.subindex:02X} ({self.name})"


# --- communication profile (CiA 301) -----------------------------------------------------
DEVICE_TYPE: Final = Entry(0x1000, 0, "I", "device type")
ERROR_REGISTER: Final = Entry(0x1001, 0, "B", "error register")
COB_ID_SYNC: Final = Entry(0x1005, 0, "I", "COB-ID SYNC")
STORE_ALL: Final = Entry(0x1010, 1, "I", "store all parameters")
RESTORE_ALL: Final = Entry(0x1011, 1, "I", "restore default parameters")
CONSUMER_HEARTBEAT_1: Final = Entry(0x1016, 1, "I", "consumer heartbeat time 1")
CONSUMER_HEARTBEAT_2: Final = Entry(0x1016, 2, "I", "consumer heartbeat time 2")
PRODUCER_HEARTBEAT: Final = Entry(0x1017, 0, "H", "producer heartbeat time")
VENDOR_ID: Final = Entry(0x1018, 1, "I", "vendor id")
PRODUCT_CODE: Final = Entry(0x1018, 2, "I", "product code")
REVISION_NUMBER: Final = Entry(0x1018, 3, "I", "revision number")
ERROR_HISTORY_COUNT: Final = Entry(0x1003, 0, "B", "number of errors")
ERROR_HISTORY_NEWEST: Final = Entry(0x1003, 1, "I", "error history (newest)")

STORE_SIGNATURE: Final = 0x65766173  #: b"save" little endian, written to 0x1010:01
RESTORE_SIGNATURE: Final = 0x64616F6C  #: b"load" little endian, written to 0x1011:01
MAXON_VENDOR_ID: Final = 0x000000FB

# --- device profile (CiA 402, maxon) -------------------------------------------------------
CONTROLWORD: Final = Entry(0x6040, 0, "H", "controlword")
STATUSWORD: Final = Entry(0x6041, 0, "H", "statusword")
MODES_OF_OPERATION: Final = Entry(0x6060, 0, "b", "modes of operation")
MODES_OF_OPERATION_DISPLAY: Final = Entry(0x6061, 0, "b", "modes of operation display")
POSITION_ACTUAL: Final = Entry(0x6064, 0, "i", "position actual value")
VELOCITY_DEMAND: Final = Entry(0x606B, 0, "i", "velocity demand value")
VELOCITY_ACTUAL: Final = Entry(0x606C, 0, "i", "velocity actual value")
CURRENT_ACTUAL: Final = Entry(0x6078, 0, "h", "current actual value")
CURRENT_AVERAGED: Final = Entry(0x2027, 0, "h", "current actual value averaged")
VELOCITY_AVERAGED: Final = Entry(0x2028, 0, "i", "velocity actual value averaged")
MAX_PROFILE_VELOCITY: Final = Entry(0x607F, 0, "I", "max profile velocity")
PROFILE_ACCELERATION: Final = Entry(0x6083, 0, "I", "profile acceleration")
PROFILE_DECELERATION: Final = Entry(0x6084, 0, "I", "profile deceleration")
QUICK_STOP_DECELERATION: Final = Entry(0x6085, 0, "I", "quick stop deceleration")
MOTION_PROFILE_TYPE: Final = Entry(0x6086, 0, "h", "motion profile type")
TARGET_VELOCITY: Final = Entry(0x60FF, 0, "i", "target velocity")
MOTOR_CONTINUOUS_CURRENT: Final = Entry(0x6410, 1, "H", "continuous current limit")
MOTOR_OUTPUT_CURRENT: Final = Entry(0x6410, 2, "H", "output current limit")
MOTOR_THERMAL_TIME_CONSTANT: Final = Entry(0x6410, 5, "H", "thermal time constant winding")
ENCODER_PULSES: Final = Entry(0x2210, 1, "I", "encoder pulse number")
SENSOR_TYPE: Final = Entry(0x2210, 2, "H", "position sensor type")
SENSOR_POLARITY: Final = Entry(0x2210, 4, "H", "position sensor polarity")
VELOCITY_NOTATION: Final = Entry(0x608B, 0, "b", "velocity notation index")
VELOCITY_DIMENSION: Final = Entry(0x608C, 0, "B", "velocity dimension index")
ACCELERATION_NOTATION: Final = Entry(0x608D, 0, "b", "acceleration notation index")
ACCELERATION_DIMENSION: Final = Entry(0x608E, 0, "B", "acceleration dimension index")
ABORT_CONNECTION_OPTION: Final = Entry(0x6007, 0, "h", "abort connection option code")
FAULT_REACTION_OPTION: Final = Entry(0x605E, 0, "h", "fault reaction option code")

HOMING_METHOD: Final = Entry(0x6098, 0, "b", "homing method")
HOMING_SPEED_SWITCH: Final = Entry(0x6099, 1, "I", "speed for switch search")
HOMING_SPEED_ZERO: Final = Entry(0x6099, 2, "I", "speed for zero search")
HOMING_ACCELERATION: Final = Entry(0x609A, 0, "I", "homing acceleration")
HOME_OFFSET: Final = Entry(0x607C, 0, "i", "home offset")
HOME_POSITION: Final = Entry(0x2081, 0, "i", "home position")

MODE_PROFILE_VELOCITY: Final = 3  #: 0x6060 value of Profile Velocity Mode
MODE_HOMING: Final = 6  #: 0x6060 value of Homing Mode
#: Statusword bits of Homing Mode (CiA 402; EPOS2 the same): 10 target reached, 12 homing attained,
#: 13 homing error. In Profile Velocity Mode bit 12 means "speed = 0" and bit 13 is unused.
SW_HOMING_ATTAINED: Final = 0x1000
SW_HOMING_ERROR: Final = 0x2000
#: Controlword bit 4 in Homing Mode: its rising edge starts homing (bits 0..3 = enable operation).
CW_HOMING_START: Final = 0x0010
NOTATION_STANDARD: Final = 0  #: 0x608B / 0x608D: values in units × 10^0
DIMENSION_RPM: Final = 0xA4  #: 0x608C / 0x608E: rev/min (velocity), rev/min/s (acceleration)
#: 0x2210:02 values for which position is quadcounts = 4 × encoder pulses (incremental encoder
#: with / without index channel); Hall sensors (3) and SSI absolute encoders (4, 5) are not.
QUADRATURE_SENSOR_TYPES: Final = frozenset({1, 2})
#: 0x6007 on host silence (heartbeat consumer timeout) — CiA 402: 0 no action, 1 fault signal
#: (FAULT REACTION ACTIVE, reaction per 0x605E, then FAULT), 2 disable voltage, 3 quick stop.
ABORT_CONNECTION_FAULT: Final = 1
#: 0x605E — CiA 402: 0 disable drive (coast), 1 slow down with 0x6084, 2 with 0x6085 (quick stop).
FAULT_REACTION_QUICK_STOP_RAMP: Final = 2

# --- PDO communication / mapping parameters ------------------------------------------------
RPDO_COMM: Final = (0x1400, 0x1401, 0x1402, 0x1403)
RPDO_MAP: Final = (0x1600, 0x1601, 0x1602, 0x1603)
TPDO_COMM: Final = (0x1800, 0x1801, 0x1802, 0x1803)
TPDO_MAP: Final = (0x1A00, 0x1A01, 0x1A02, 0x1A03)
RPDO_BASE: Final = (0x200, 0x300, 0x400, 0x500)
TPDO_BASE: Final = (0x180, 0x280, 0x380, 0x480)
PDO_INVALID: Final = 0x8000_0000  #: COB-ID bit 31: PDO does not exist / not valid
PDO_NO_RTR: Final = 0x4000_0000  #: COB-ID bit 30: no RTR allowed on this PDO
TRANS_SYNC: Final = 1
TRANS_ASYNC: Final = 255

#: Objects of the driver's PDO layout.
RPDO1_CONTENT: Final = (CONTROLWORD, TARGET_VELOCITY)
TPDO1_CONTENT: Final = (STATUSWORD, VELOCITY_AVERAGED)
TPDO2_CONTENT: Final = (POSITION_ACTUAL, CURRENT_AVERAGED)
RPDO1_STRUCT: Final = struct.Struct("<Hi")  #: controlword, target velocity [rpm]
TPDO1_STRUCT: Final = struct.Struct("<Hi")  #: statusword, averaged velocity [rpm]
TPDO2_STRUCT: Final = struct.Struct("<ih")  #: position [qc], averaged current [mA]

# --- pre-defined connection set ------------------------------------------------------------
NMT_COB: Final = 0x000
SYNC_COB: Final = 0x080
EMCY_BASE: Final = 0x080
SDO_TX_BASE: Final = 0x580  #: server → client
SDO_RX_BASE: Final = 0x600  #: client → server
HEARTBEAT_BASE: Final = 0x700
NMT_START: Final = 0x01
NMT_STOP: Final = 0x02
NMT_PRE_OPERATIONAL: Final = 0x80
NMT_RESET_NODE: Final = 0x81
NMT_RESET_COMMUNICATION: Final = 0x82
NMT_STATE_BOOTUP: Final = 0x00
NMT_STATE_STOPPED: Final = 0x04
NMT_STATE_OPERATIONAL: Final = 0x05
NMT_STATE_PRE_OPERATIONAL: Final = 0x7F

# --- EMCY ----------------------------------------------------------------------------------
EMCY_HEARTBEAT: Final = 0x8130
#: EMCY error codes of EPOS/EPOS2 ([FW] §12.2, [HDR]).
EMCY_TEXT: Final[dict[int, str]] = {
    0x0000: "no error / error reset",
    0x1000: "generic error",
    0x2310: "over-current",
    0x3210: "over-voltage",
    0x3220: "under-voltage",
    0x4210: "over-temperature",
    0x5113: "supply voltage (+5 V) too low",
    0x5114: "supply voltage output stage too low",
    0x6100: "internal software error",
    0x6320: "software parameter error",
    0x7320: "position sensor error",
    0x8110: "CAN overrun (objects lost)",
    0x8111: "CAN overrun",
    0x8120: "CAN passive mode",
    0x8130: "CAN life guard / heartbeat error",
    0x8150: "CAN transmit COB-ID collision",
    0x81FD: "CAN bus off",
    0x81FE: "CAN Rx queue overrun",
    0x81FF: "CAN Tx queue overrun",
    0x8210: "PDO length error",
    0x8611: "following error",
    0xFF01: "hall sensor error",
    0xFF02: "index processing error",
    0xFF03: "encoder resolution error",
    0xFF04: "hall sensor not found",
    0xFF06: "negative limit switch",
    0xFF07: "positive limit switch",
    0xFF08: "hall angle detection error",
    0xFF09: "software position limit",
    0xFF0A: "position sensor breach",
    0xFF0B: "system overloaded",
    0xFF0C: "interpolated position mode error",
    0xFF0D: "auto tuning identification error",
    0xFF0F: "gear scaling factor error",
    0xFF10: "controller gain error",
    0xFF11: "main sensor direction error",
    0xFF12: "auxiliary sensor direction error",
}


def emcy_text(code: int) -> str:
    """Human-readable meaning of an EPOS2 EMCY error code."""
    text = EMCY_TEXT.get(code)
    if text is not None:
        return text
    if code & 0xFF00 == 0xFF00:
        return "device specific error"
    return "unknown error"
