"""A small CDR writer: the ROS 2 wire encoding of the few message types ebplan publishes.

ROS 2 (Fast-CDR in rmw_zenoh and every DDS rmw) serialises a message as plain CDR (XCDR1),
little endian, behind the 4-byte encapsulation header ``00 01 00 00`` (CDR_LE, no options).
Each primitive is aligned to its own size (float64 to 8), counted from the first byte after the
header; a string is a uint32 length that counts the terminating NUL, the UTF-8 bytes and the NUL;
a sequence is a uint32 element count, then the elements. Structs add no padding of their own.

Only what our types need is here (int32, uint32, float64, string, sequences of those, nested
structs written field by field). The tests decode every message with rosbags' Jazzy type store,
another implementation, and compare the bytes with its serialiser.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

#: CDR_LE, options 0 (what rmw_zenoh and the DDS rmws put in front of every payload)
HEADER = b"\x00\x01\x00\x00"

_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")
_F64 = struct.Struct("<d")
_TIME = struct.Struct("<iI")


class CdrWriter:
    """Appends CDR fields to a buffer that starts with the encapsulation header."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(HEADER)

    def _align(self, size: int) -> None:
        pad = -(len(self.buf) - 4) % size  # counted from after the 4-byte header
        if pad:
            self.buf += bytes(pad)

    def int32(self, value: int) -> None:
        self._align(4)
        self.buf += _I32.pack(value)

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buf += _U32.pack(value)

    def float64(self, value: float) -> None:
        self._align(8)
        self.buf += _F64.pack(value)

    def string(self, text: str) -> None:
        data = text.encode("utf-8")
        self.uint32(len(data) + 1)
        self.buf += data
        self.buf += b"\x00"

    def strings(self, items: Sequence[str]) -> None:
        """``string[]``."""
        self.uint32(len(items))
        for text in items:
            self.string(text)

    def float64_fields(self, values: Sequence[float]) -> None:
        """Consecutive float64 fields (a struct of them, e.g. a Vector3 and a Quaternion): aligned
        once, no count."""
        self._align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)

    def float64s(self, values: Sequence[float]) -> None:
        """``float64[]`` (an empty sequence is a count of 0 and no padding)."""
        self.uint32(len(values))
        if values:
            self._align(8)
            self.buf += struct.pack(f"<{len(values)}d", *values)

    def time(self, ns: int) -> None:
        """``builtin_interfaces/Time`` (and ``Duration``) from nanoseconds: int32 sec, uint32 nanosec."""
        self._align(4)
        self.buf += _TIME.pack(*divmod(ns, 1_000_000_000))

    def bytes(self) -> bytes:
        return bytes(self.buf)
