"""systemd's notification protocol (``sd_notify``), without a dependency.

One ``AF_UNIX``/``SOCK_DGRAM`` datagram to ``$NOTIFY_SOCKET`` per message (a leading ``@`` is
the abstract namespace). Without ``NOTIFY_SOCKET`` every call is a no-op, so the service runs
the same outside systemd. ``WATCHDOG=1`` must come from the control loop itself, so that a
hung loop trips the watchdog; :meth:`Notifier.watchdog_due` says when (every half
``WATCHDOG_USEC``, and only if ``WATCHDOG_PID`` is unset or ours).
"""

from __future__ import annotations

import os
import socket


class Notifier:
    """Sends READY/STATUS/WATCHDOG/STOPPING; failures are counted, never raised."""

    def __init__(self, environ: dict[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        addr = env.get("NOTIFY_SOCKET", "")
        self.address = "\0" + addr[1:] if addr.startswith("@") else addr
        self.errors = 0
        self._sock: socket.socket | None = None
        if self.address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._sock.setblocking(False)
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        mine = not pid or pid == str(os.getpid())
        #: seconds between WATCHDOG=1 messages (half the watchdog timeout), None if not armed
        self.watchdog_period_s: float | None = int(usec) / 2e6 if usec.isdigit() and int(usec) > 0 and mine else None
        self._next_watchdog = 0.0

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, message: str) -> bool:
        if self._sock is None:
            return False
        try:
            self._sock.sendto(message.encode(), self.address)
            return True
        except OSError:
            self.errors += 1
            return False

    def ready(self, status: str = "") -> None:
        self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def status(self, status: str) -> None:
        self.notify(f"STATUS={status}")

    def stopping(self) -> None:
        self.notify("STOPPING=1")

    def watchdog_due(self, now: float) -> bool:
        """True when a WATCHDOG=1 should be sent at monotonic time ``now``."""
        if self.watchdog_period_s is None or self._sock is None or now < self._next_watchdog:
            return False
        self._next_watchdog = now + self.watchdog_period_s
        return True

    def watchdog(self) -> None:
        self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
