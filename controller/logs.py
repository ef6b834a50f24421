"""Logging of the ebplan commands: journald-native under systemd, plain lines on a terminal.

:func:`setup_logging` (``ebplan run --log-level``, reusable by a daemon) picks one handler for the
root logger:

- **the journal**, when stderr *is* the journal: systemd sets ``$JOURNAL_STREAM`` to the
  ``device:inode`` of the stream it connected stderr to, so the two are compared
  (``sd_journal_stream_fd(3)``: a redirected stderr of a child is not the journal). Records then go
  as datagrams of the journal's native protocol to ``/run/systemd/journal/socket``
  (``$EBPLAN_JOURNAL_SOCKET`` overrides the path, for tests): ``MESSAGE=`` (the traceback
  included), ``PRIORITY=`` (syslog 0..7 from the level), ``SYSLOG_IDENTIFIER=ebplan``,
  ``CODE_FILE=``/``CODE_LINE=``/``CODE_FUNC=``, ``EBPLAN_LOGGER=``, the context of the run
  (:func:`set_context`: ``EBPLAN_RUN_ID=``, ``EBPLAN_STATE=``) and every ``EBPLAN_*`` key given
  as ``extra=`` (``logger.info("...", extra={"EBPLAN_AXIS": 2})``). journald stamps each entry
  itself, so no timestamp is written. A record too large for one datagram goes through a
  sealed memfd, as ``sd_journal_send`` does. If the socket cannot be reached, stderr lines
  prefixed with the sd-daemon priority (``<3>message``; ``sd-daemon(3)``), which journald
  parses on a stream, again without a timestamp;
- **a terminal or a file**: ``2026-12-16 04:14:17,123 INFO ebplan.service: message`` lines.

canopen and python-can log at WARNING and above only (their INFO lines are per SDO).
"""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import struct
import sys
import threading
from collections.abc import Mapping
from typing import Any, Final, TextIO

JOURNAL_SOCKET: Final = "/run/systemd/journal/socket"
SOCKET_ENV: Final = "EBPLAN_JOURNAL_SOCKET"  #: overrides :data:`JOURNAL_SOCKET` (tests)
IDENTIFIER: Final = "ebplan"
LEVELS: Final = ("debug", "info", "warning", "error")  #: the choices of ``--log-level``
TERMINAL_FORMAT: Final = "%(asctime)s %(levelname)s %(name)s: %(message)s"
_FIELD_PREFIX: Final = "EBPLAN_"
_QUIET: Final = ("canopen", "can")

_context: dict[str, str] = {}
_context_lock = threading.Lock()


def set_context(**fields: object) -> None:
    """Fields added to every record from now on, as ``EBPLAN_<NAME>`` (``run_id=...`` →
    ``EBPLAN_RUN_ID``); a value of None removes the field."""
    with _context_lock:
        for name, value in fields.items():
            key = _FIELD_PREFIX + name.upper()
            if value is None:
                _context.pop(key, None)
            else:
                _context[key] = str(value)


def context() -> dict[str, str]:
    """A copy of the fields :func:`set_context` set."""
    with _context_lock:
        return dict(_context)


def syslog_priority(levelno: int) -> int:
    """syslog priority of a logging level: CRITICAL 2, ERROR 3, WARNING 4, INFO 6, DEBUG 7."""
    if levelno >= logging.CRITICAL:
        return 2
    if levelno >= logging.ERROR:
        return 3
    if levelno >= logging.WARNING:
        return 4
    if levelno >= logging.INFO:
        return 6
    return 7


def stderr_is_journal(stream: TextIO | None = None, environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``stream`` (default stderr) is the stream systemd connected to the journal
    (``$JOURNAL_STREAM`` = its ``device:inode``)."""
    env = os.environ if environ is None else environ
    value = env.get("JOURNAL_STREAM", "")
    dev, _, ino = value.partition(":")
    if not (dev.isdigit() and ino.isdigit()):
        return False
    try:
        st = os.fstat((stream or sys.stderr).fileno())
    except (OSError, ValueError, AttributeError):
        return False
    return (st.st_dev, st.st_ino) == (int(dev), int(ino))


def _field(key: str, value: str) -> bytes:
    """One field of the native protocol: ``KEY=value\\n``, or the binary-safe form for a value with
    a newline: ``KEY\\n`` + its length (64-bit little endian) + value + ``\\n``."""
    data = value.encode("utf-8", "replace")
    name = key.encode("ascii")
    if b"\n" in data:
        return name + b"\n" + struct.pack("<Q", len(data)) + data + b"\n"
    return name + b"=" + data + b"\n"


def _field_name(key: str) -> str | None:
    """``key`` as a journal field name (uppercase letters, digits, underscore; not first a digit
    or an underscore), or None."""
    name = key.upper()
    if not name or name[0] == "_" or name[0].isdigit():
        return None
    if not all(c.isascii() and (c.isalnum() or c == "_") for c in name):
        return None
    return name[:64]


class JournalHandler(logging.Handler):
    """Sends records to journald over its native protocol (module docstring).

    :param path: the journal socket. A record that cannot be sent (no socket, no journald) goes to
        ``fallback`` as a ``<priority>message`` line instead, and so do the records after it
        until the socket answers again.
    """

    def __init__(
        self, path: str = JOURNAL_SOCKET, fallback: TextIO | None = None, identifier: str = IDENTIFIER
    ) -> None:
        super().__init__()
        self.path = path
        self.identifier = identifier
        self._fallback = PriorityPrefixHandler(fallback or sys.stderr)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._sock.setblocking(True)
        self.sent = 0  #: records the journal took
        self.fell_back = 0  #: records written to the fallback stream

    def reachable(self) -> bool:
        """Whether the socket takes a datagram now (an empty one: journald ignores it)."""
        try:
            self._sock.sendto(b"", self.path)
        except OSError:
            return False
        return True

    def payload(self, record: logging.LogRecord) -> bytes:
        """The native-protocol datagram of ``record``."""
        message = self.format(record)
        fields = [
            _field("MESSAGE", message),
            _field("PRIORITY", str(syslog_priority(record.levelno))),
            _field("SYSLOG_IDENTIFIER", self.identifier),
            _field("CODE_FILE", record.pathname),
            _field("CODE_LINE", str(record.lineno)),
            _field("CODE_FUNC", record.funcName or ""),
            _field("EBPLAN_LOGGER", record.name),
        ]
        extra = context()
        for key, value in vars(record).items():
            if key.startswith(_FIELD_PREFIX) and value is not None:
                extra[key] = str(value)
        for key, value in extra.items():
            name = _field_name(key)
            if name is not None:
                fields.append(_field(name, value))
        return b"".join(fields)

    def emit(self, record: logging.LogRecord) -> None:
        try:
            data = self.payload(record)
        except Exception:
            self.handleError(record)
            return
        try:
            try:
                self._sock.sendto(data, self.path)
            except OSError as exc:
                if exc.errno not in (90, 105):  # EMSGSIZE, ENOBUFS: too large for a datagram
                    raise
                self._send_memfd(data)
            self.sent += 1
        except OSError:
            self.fell_back += 1
            self._fallback.emit(record)

    def _send_memfd(self, data: bytes) -> None:
        """A large record: written to a sealed memfd whose descriptor is sent instead (journald's rule)."""
        fd = os.memfd_create("ebplan-journal", os.MFD_ALLOW_SEALING)
        try:
            os.write(fd, data)
            with contextlib.suppress(OSError, AttributeError):
                import fcntl

                fcntl.fcntl(
                    fd,
                    fcntl.F_ADD_SEALS,
                    fcntl.F_SEAL_SHRINK | fcntl.F_SEAL_GROW | fcntl.F_SEAL_WRITE | fcntl.F_SEAL_SEAL,
                )
            self._sock.sendmsg([], [(socket.SOL_SOCKET, socket.SCM_RIGHTS, struct.pack("i", fd))], 0, self.path)
        finally:
            os.close(fd)

    def close(self) -> None:
        self._sock.close()
        super().close()


class PriorityPrefixHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """stderr lines ``<N>message`` (sd-daemon priority prefix, no timestamp): what journald parses
    on a stream when its native socket is not there; a multi-line message is prefixed per line."""

    def __init__(self, stream: TextIO) -> None:
        super().__init__(stream)

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{syslog_priority(record.levelno)}>"
        text = super().format(record)
        return "\n".join(prefix + line for line in text.splitlines() or [""])


def setup_logging(
    level: str = "info",
    stream: TextIO | None = None,
    environ: Mapping[str, str] | None = None,
    identifier: str = IDENTIFIER,
) -> logging.Handler:
    """Route the root logger to the journal, a prefixed stream or plain lines (module docstring),
    at ``level`` (one of :data:`LEVELS`); replaces handlers an earlier call installed. Returns the
    handler."""
    if level not in LEVELS:
        raise ValueError(f"log level {level!r}: one of {', '.join(LEVELS)}")
    env = os.environ if environ is None else environ
    out = stream or sys.stderr
    handler: logging.Handler
    if stderr_is_journal(out, env):
        journal = JournalHandler(env.get(SOCKET_ENV) or JOURNAL_SOCKET, fallback=out, identifier=identifier)
        if journal.reachable():
            handler = journal
        else:
            journal.close()
            handler = PriorityPrefixHandler(out)
        handler.setFormatter(logging.Formatter("%(message)s"))
    else:
        handler = logging.StreamHandler(out)
        handler.setFormatter(logging.Formatter(TERMINAL_FORMAT))
    root = logging.getLogger()
    for old in list(root.handlers):
        if getattr(old, "_ebplan", False):
            root.removeHandler(old)
            old.close()
    setattr(handler, "_ebplan", True)  # noqa: B010 (marks the handler as ours for the next call)
    root.addHandler(handler)
    root.setLevel(getattr(logging, level.upper()))
    for name in _QUIET:
        logging.getLogger(name).setLevel(max(logging.WARNING, root.level))
    return handler


def log_fields(**fields: Any) -> dict[str, Any]:
    """``extra=`` for structured fields: ``log_fields(axis=2)`` → ``{"EBPLAN_AXIS": 2}``."""
    return {_FIELD_PREFIX + k.upper(): v for k, v in fields.items()}
