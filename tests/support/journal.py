"""A fake journald: an AF_UNIX datagram server in a directory, parsing the native protocol (fields
``KEY=value``, the binary-safe ``KEY\\n<len64>value``, and a record in a memfd sent as SCM_RIGHTS)."""

from __future__ import annotations

import array
import os
import socket
import struct
import threading
from pathlib import Path


def parse(data: bytes) -> dict[str, str]:
    """One native-protocol datagram → its fields (a repeated field keeps the last value)."""
    fields: dict[str, str] = {}
    i = 0
    while i < len(data):
        nl = data.index(b"\n", i)
        line = data[i:nl]
        if b"=" in line:
            key, _, value = line.partition(b"=")
            fields[key.decode()] = value.decode()
            i = nl + 1
        else:
            (size,) = struct.unpack("<Q", data[nl + 1 : nl + 9])
            fields[line.decode()] = data[nl + 9 : nl + 9 + size].decode()
            i = nl + 9 + size + 1
    return fields


class FakeJournal:
    """Receives datagrams on ``path`` in a thread; :attr:`records` are the parsed ones."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.records: list[dict[str, str]] = []
        self.memfd_records = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        fds = array.array("i")
        while not self._stop.is_set():
            try:
                data, anc, _, _ = self.sock.recvmsg(1 << 20, socket.CMSG_SPACE(fds.itemsize))
            except TimeoutError:
                continue
            except OSError:
                return
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_RIGHTS:
                    (fd,) = struct.unpack("i", payload[: fds.itemsize])
                    os.lseek(fd, 0, os.SEEK_SET)  # journald maps the whole memfd, whatever its offset
                    with os.fdopen(fd, "rb") as f:
                        data = f.read()
                    self.memfd_records += 1
            if data:  # an empty datagram is a reachability probe
                self.records.append(parse(data))

    def messages(self) -> list[str]:
        return [r.get("MESSAGE", "") for r in list(self.records)]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()
