"""Object dictionary and strict SDO server of the simulated EPOS2.

The dictionary is the project's device description, ``drivers/epos2/epos2.eds``, loaded for one
node and model (:func:`drivers.epos2.eds.load_od`). :class:`StrictEpos2Node` is a canopen
``LocalNode`` that refuses, with the abort code of a real drive, what a real EPOS2 refuses and
canopen lets through (canopen checks only access and, with one code, the byte length):

- objects and sub-indices the drive does not have, also for ARRAY objects and for a VAR read or
  written with a sub-index other than 0;
- byte lengths above / below the object's size;
- values outside the EDS ``LowLimit``/``HighLimit``, or outside the value set of an object
  without limits (``models.toml [value_sets]``: modes of operation, notations, sensor types,
  option codes, PDO transmission types ...);
- PDO rules: mapping entries and sub0 only while the PDO is invalid (COB-ID bit 31) and entries
  only while sub0 = 0; an entry names an existing, PDO-mappable object of the right direction
  (RPDO: writable, TPDO: readable) with its exact size; at most 64 bits per PDO; the CAN-ID of a
  valid PDO does not change; no 29-bit CAN-ID; the inhibit time only while invalid; no PDO
  parameter at all in NMT OPERATIONAL;
- a consumer heartbeat entry for a producer another entry watches, or for node id 0 / > 127;
- store / restore with a wrong signature.

Every refusal raises :class:`canopen.SdoAbortedError` with one of the ``ABORT_*`` codes below;
docs/epos2-sim-strictness.md gives the source of each. Which check comes first when several fail
is not documented for the EPOS2; here: object, sub-index, access, length, range/value set, PDO
and NMT rules.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Final

import canopen
from canopen import objectdictionary as cod

from drivers.epos2.eds import declared_subindices, load_od
from drivers.epos2.models import VALUE_SET_OBJECTS, VALUE_SETS

# --- abort codes (sources: docs/epos2-sim-strictness.md) ------------------------------------------
ABORT_WRITE_READ_ONLY: Final = 0x06010002  #: write to a ro / const object
ABORT_NO_OBJECT: Final = 0x06020000  #: object does not exist (also named in a mapping entry)
ABORT_NOT_MAPPABLE: Final = 0x06040041  #: mapping entry: not mappable, wrong direction or size
ABORT_PDO_LENGTH: Final = 0x06040042  #: mapped objects exceed 64 bits
ABORT_PARAM_INCOMPATIBLE: Final = 0x06040043  #: a second consumer entry for the same producer
ABORT_LENGTH_HIGH: Final = 0x06070012  #: more bytes than the object's size
ABORT_LENGTH_LOW: Final = 0x06070013  #: fewer bytes than the object's size
ABORT_NO_SUBINDEX: Final = 0x06090011  #: sub-index does not exist
ABORT_RANGE: Final = 0x06090030  #: value outside the range or value set
ABORT_STORE: Final = 0x08000020  #: store / restore refused (wrong signature)
ABORT_DEVICE_STATE: Final = 0x08000022  #: PDO parameter written in NMT OPERATIONAL
ABORT_PDO_WHILE_VALID: Final = ABORT_RANGE  #: mapping written while the PDO is valid / sub0 != 0

STORE_SIGNATURE: Final = 0x65766173  #: b"save"
RESTORE_SIGNATURE: Final = 0x64616F6C  #: b"load"
_SIGNATURE: Final = {0x1010: STORE_SIGNATURE, 0x1011: RESTORE_SIGNATURE}
_INVALID: Final = 0x8000_0000  # COB-ID bit 31
_EXTENDED: Final = 0x2000_0000  # COB-ID bit 29
_PDO_BITS: Final = 64


def build_object_dictionary(node_id: int, model: str = "70/10") -> cod.ObjectDictionary:
    """The dictionary of one simulated EPOS2 ``model`` at ``node_id`` (from ``epos2.eds``).

    The serial number 0x1018:04 is the node id (the EDS cannot know it).
    """
    d = load_od(node_id, model)
    identity = d[0x1018]
    if isinstance(identity, cod.ODRecord):
        identity[4].default = node_id
    return d


def _is_map(index: int) -> bool:
    return 0x1600 <= index <= 0x17FF or 0x1A00 <= index <= 0x1BFF


class StrictEpos2Node(canopen.LocalNode):
    """A ``LocalNode`` that refuses what a real EPOS2 refuses (module docstring).

    :param node_id: the node id.
    :param od: its dictionary (:func:`build_object_dictionary`).
    :param nmt_state: the drive's NMT state as canopen names it ("OPERATIONAL", ...).
    """

    def __init__(self, node_id: int, od: cod.ObjectDictionary, nmt_state: Callable[[], str]) -> None:
        super().__init__(node_id, od)
        self._nmt_state = nmt_state
        # First in line: LocalNode's own callback (0x1017 starts the heartbeat) and the device's
        # must not see a value that is then refused.
        self._write_callbacks.insert(0, self._refuse)

    # ------------------------------------------------------------------ lookup and size
    def _find_object(self, index: int, subindex: int) -> cod.ODVariable:
        if index not in self.object_dictionary:
            raise canopen.SdoAbortedError(ABORT_NO_OBJECT)
        obj = self.object_dictionary[index]
        if isinstance(obj, cod.ODVariable):
            if subindex != 0:
                raise canopen.SdoAbortedError(ABORT_NO_SUBINDEX)
            return obj
        if subindex not in obj.subindices:  # an ODArray "contains" every 1..255
            raise canopen.SdoAbortedError(ABORT_NO_SUBINDEX)
        return obj[subindex]

    def set_data(self, index: int, subindex: int, data: bytes, check_writable: bool = False) -> None:
        """LocalNode's write, with the EPOS's two length codes instead of canopen's one."""
        var = self._find_object(index, subindex)
        if check_writable and not var.writable:
            raise canopen.SdoAbortedError(ABORT_WRITE_READ_ONLY)
        if var.data_type in cod.NUMBER_TYPES:
            size = len(var) // 8
            if len(data) > size:
                raise canopen.SdoAbortedError(ABORT_LENGTH_HIGH)
            if len(data) < size:
                raise canopen.SdoAbortedError(ABORT_LENGTH_LOW)
        super().set_data(index, subindex, data, check_writable)

    def stored(self, index: int, subindex: int = 0) -> int:
        """The value held for an entry (written, else its EDS default), without read callbacks."""
        var = self._find_object(index, subindex)
        raw = self.data_store.get(index, {}).get(subindex)
        if raw is not None:
            return int(var.decode_raw(raw))
        if not isinstance(var.default, int):
            raise ValueError(f"0x{index:04X}:{subindex:02X} has no DefaultValue in the EDS")
        return var.default

    # ------------------------------------------------------------------ write rules
    def _refuse(self, index: int, subindex: int, od: cod.ODVariable, data: bytes) -> None:
        value = od.decode_raw(bytes(data)) if od.data_type in cod.NUMBER_TYPES else None
        if not isinstance(value, int):
            return
        if (od.min is not None and value < od.min) or (od.max is not None and value > od.max):
            raise canopen.SdoAbortedError(ABORT_RANGE)
        allowed = VALUE_SET_OBJECTS.get((index, subindex))
        if allowed is not None and value not in VALUE_SETS[allowed]:
            raise canopen.SdoAbortedError(ABORT_RANGE)
        if 0x1400 <= index <= 0x1BFF:
            if self._nmt_state() == "OPERATIONAL":
                raise canopen.SdoAbortedError(ABORT_DEVICE_STATE)
            if _is_map(index):
                self._mapping_rules(index, subindex, value)
            else:
                self._communication_rules(index, subindex, value)
        elif index == 0x1016 and subindex > 0:
            self._heartbeat_rules(subindex, value)
        elif index in _SIGNATURE and subindex > 0 and value != _SIGNATURE[index]:
            raise canopen.SdoAbortedError(ABORT_STORE)

    def _valid(self, comm: int) -> tuple[bool, int]:
        cob = self.stored(comm, 1)
        return not cob & _INVALID, cob

    def _communication_rules(self, index: int, subindex: int, value: int) -> None:
        valid, cob = self._valid(index)
        if subindex == 1:
            if value & _EXTENDED:
                raise canopen.SdoAbortedError(ABORT_RANGE)  # 29-bit CAN-IDs: not supported
            if valid and not value & _INVALID and (value & 0x7FF) != (cob & 0x7FF):
                raise canopen.SdoAbortedError(ABORT_RANGE)  # CiA 301: invalidate before a new CAN-ID
        elif subindex == 3 and valid:
            raise canopen.SdoAbortedError(ABORT_RANGE)  # CiA 301: inhibit time only while invalid

    def _mapping_rules(self, index: int, subindex: int, value: int) -> None:
        valid, _ = self._valid(index - 0x200)
        if valid:
            raise canopen.SdoAbortedError(ABORT_PDO_WHILE_VALID)
        if subindex == 0:
            bits = 0
            for k in range(1, value + 1):
                entry = self.stored(index, k)
                if entry == 0:
                    raise canopen.SdoAbortedError(ABORT_PDO_WHILE_VALID)  # an empty entry among 1..n
                bits += entry & 0xFF
            if bits > _PDO_BITS:
                raise canopen.SdoAbortedError(ABORT_PDO_LENGTH)
            return
        if self.stored(index, 0) != 0:
            raise canopen.SdoAbortedError(ABORT_PDO_WHILE_VALID)
        if value:
            self._mappable(value, receive=index < 0x1800)

    def _mappable(self, entry: int, *, receive: bool) -> None:
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        var = self._find_object(index, sub)  # 0x06020000 / 0x06090011 for what the drive lacks
        if not var.pdo_mappable or bits != len(var):
            raise canopen.SdoAbortedError(ABORT_NOT_MAPPABLE)
        if (receive and not var.writable) or (not receive and not var.readable):
            raise canopen.SdoAbortedError(ABORT_NOT_MAPPABLE)

    def _heartbeat_rules(self, subindex: int, value: int) -> None:
        producer, ms = (value >> 16) & 0xFF, value & 0xFFFF
        if not ms:
            return
        if not 1 <= producer <= 127:
            raise canopen.SdoAbortedError(ABORT_RANGE)
        array = self.object_dictionary[0x1016]
        if not isinstance(array, cod.ODVariable):
            for other in declared_subindices(array):
                if other in (0, subindex):
                    continue
                watched = self.stored(0x1016, other)
                if watched & 0xFFFF and (watched >> 16) & 0xFF == producer:
                    raise canopen.SdoAbortedError(ABORT_PARAM_INCOMPATIBLE)
