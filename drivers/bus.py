"""CAN bus factory over python-can.

:func:`open_bus` builds a ``can.BusABC`` from a :class:`~drivers.settings.BusSpec` (the ``[drives]``
table is one):

- ``socketcan`` on ``can0`` / ``vcan0`` (Linux kernel SocketCAN),
- ``virtual`` (python-can's in-process bus; every bus on the same channel name sees the others),
- ``socketcand`` (the rawmode TCP protocol; see :mod:`sim.devices.socketcand_hub`), through
  :class:`SocketcandBus`: python-can's client, except that the server closing the connection is
  an error (python-can's client reads the end of stream as "no frame" and spins on it, so a
  vanished server would look like a silent bus to the receive thread forever).

Every bus is opened with ``ignore_config=True`` (socketcand: constructed directly, which reads
no configuration either) so that ``~/.canrc`` or ``CAN_*`` environment variables cannot change
it, and python-can's configuration auto-detection (``detect_available_configs``, which binds
UDP 0.0.0.0:42000) is never called.

The bus load of the driver's cyclic traffic is :mod:`drivers.busload` (pure, so that the
configuration can check it too).
"""

from __future__ import annotations

import select
import socket
import time
from collections import deque

import can
from can.interfaces.socketcand import SocketCanDaemonBus
from can.interfaces.socketcand.socketcand import convert_ascii_message_to_can_message

from drivers.errors import BusError, DriveConfigError
from drivers.settings import BusSpec

__all__ = ["BusSpec", "SocketcandBus", "open_bus", "socketcan_available"]


class SocketcandBus(SocketCanDaemonBus):
    """python-can's socketcand client, with two fixes.

    - The server closing the connection raises ``can.CanError``. The upstream ``_recv_internal``
      returns "no frame" when ``recv`` reads the end of the stream, so its receive thread would
      spin on a closed socket and never report it. Here, whenever it returns no frame, a
      non-blocking peek tells a timeout (nothing to read) from the end of the stream (readable,
      zero bytes); the latter raises, which stops python-can's ``Notifier`` thread with that
      error (canopen re-raises it on the next send).
    - The handshake keeps frames that arrive with the server's last ``< ok >``. Upstream reads each
      reply with one ``recv`` and wants it exactly: on a busy bus (drives' and idle hosts'
      heartbeats) the first relayed frame often shares that read, and the connection was refused
      ("Expected '< ok >' got: '< ok >< frame 702 … >'"). Each reply is awaited at most
      ``handshake_timeout_s`` (upstream waits for ever on a server that accepts and says nothing);
      a failed handshake closes its socket.
    """

    def __init__(self, channel: str, host: str, port: int, *, handshake_timeout_s: float = 2.0) -> None:
        self._handshake_timeout_s = handshake_timeout_s
        try:
            super().__init__(channel=channel, host=host, port=port, tcp_tune=True)
        except BaseException:
            sock = getattr(self, "_SocketCanDaemonBus__socket", None)
            if sock is not None:
                sock.close()
            raise
        self._socket().settimeout(None)  # from here on upstream waits with select()

    def _socket(self) -> socket.socket:
        sock: socket.socket = getattr(self, "_SocketCanDaemonBus__socket")  # noqa: B009 (upstream private)
        return sock

    def _expect_msg(self, msg: str) -> None:
        sock = self._socket()
        sock.settimeout(self._handshake_timeout_s)
        try:
            text = sock.recv(256).decode("ascii")
            while len(text) < len(msg) and msg.startswith(text) and text:  # the reply split over two reads
                text += sock.recv(256).decode("ascii")
        except TimeoutError:
            raise can.CanError(
                f"the socketcand server did not answer {msg!r} within {self._handshake_timeout_s:g} s"
            ) from None
        if not text.startswith(msg):
            raise can.CanError(f"Expected '{msg}' got: '{text}'")
        rest = text[len(msg) :]
        frames: deque[can.Message] = getattr(self, "_SocketCanDaemonBus__message_buffer")  # noqa: B009
        while (end := rest.find(">")) != -1:  # complete frames: to the messages; a partial one waits
            parsed = convert_ascii_message_to_can_message(rest[: end + 1])
            if parsed is not None:
                parsed.channel = self.channel
                frames.append(parsed)
            rest = rest[end + 1 :]
        setattr(self, "_SocketCanDaemonBus__receive_buffer", rest)  # noqa: B010

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg, filtered = super()._recv_internal(timeout)
        if msg is None and self._closed_by_server():
            raise can.CanError(f"connection closed by the socketcand server ({self.channel_info})")
        return msg, filtered

    def _closed_by_server(self) -> bool:
        sock = self._socket()
        try:
            readable, _, _ = select.select([sock], [], [], 0)
            if not readable:
                return False
            return sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except BlockingIOError:
            return False
        except (OSError, ValueError):  # reset, or already closed (fileno -1)
            return True


def open_bus(spec: BusSpec) -> can.BusABC:
    """Open the bus described by ``spec``; :class:`BusError` if python-can cannot."""
    try:
        if spec.interface == "virtual":
            return can.Bus(
                interface="virtual",
                channel=spec.channel,
                receive_own_messages=False,
                ignore_config=True,
            )
        if spec.interface == "socketcan":
            return can.Bus(
                interface="socketcan",
                channel=spec.channel,
                receive_own_messages=False,
                ignore_config=True,
            )
        if spec.interface == "socketcand":
            # python-can's client retries a refused connection for 10 s, logging each try: probe
            # first, within connect_timeout_s, so an absent server is one clear error
            _probe_tcp(spec.host, spec.port, spec.connect_timeout_s)
            # Constructed directly (not through can.Bus): no configuration file or environment
            # variable is read either way.
            return SocketcandBus(
                channel=spec.channel, host=spec.host, port=spec.port, handshake_timeout_s=spec.connect_timeout_s
            )
    except (can.CanError, OSError, TimeoutError, ValueError) as exc:
        raise BusError(f"cannot open {spec.interface} bus {spec.channel!r}: {exc}") from exc
    raise DriveConfigError(f"unknown CAN interface {spec.interface!r}")


def _probe_tcp(host: str, port: int, timeout_s: float) -> None:
    """A TCP connection to ``host:port`` within ``timeout_s`` (retried every 0.1 s), closed again;
    :class:`BusError` naming the server if none is had."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((host, port), timeout=max(0.05, left)):
                return
        except OSError as exc:
            if time.monotonic() + 0.1 >= deadline:
                raise BusError(
                    f"no socketcand server at {host}:{port} within {timeout_s:g} s: {exc.strerror or exc}"
                ) from exc
            time.sleep(0.1)


def socketcan_available(channel: str = "vcan0") -> tuple[bool, str]:
    """Whether a SocketCAN ``channel`` can be bound here, and why not if it cannot."""
    af_can = getattr(socket, "AF_CAN", None)
    if af_can is None:
        return False, "this Python has no socket.AF_CAN"
    try:
        with socket.socket(af_can, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind((channel,))
    except OSError as exc:
        return False, f"SocketCAN {channel} unavailable: {exc}"
    return True, ""
