"""MCAP files: writing them safely, reading them back, checking every message, recovering a cut one.

An MCAP file (the ``mcap`` package) holds channels of JSON messages, each channel with its JSON
Schema, plus metadata records and attachments; Foxglove, PlotJuggler and Rerun open it directly.
:class:`McapWriter` writes the metadata (``ebplan.run``, ``ebplan.versions``) and the attachments
(the effective config) *first*, so even a file cut by a kill carries them; it closes a chunk at
least every ``flush_s`` (1 s), so a SIGKILL loses at most that much, and :func:`recover` rebuilds
an indexed file from what a killed writer left. :func:`check` reads a file with mcap's reader
(CRCs checked) and validates every message against its channel's schema.
"""

from __future__ import annotations

import json
import logging
import platform
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import IO, Any

from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from controller.views import schemas

logger = logging.getLogger("ebplan.mcap")

CHUNK_SIZE = 256 * 1024
FLUSH_S = 1.0


def versions() -> dict[str, str]:
    """The software that wrote a file: ebplan and the libraries its numbers depend on."""
    out = {"python": platform.python_version()}
    for dist in ("ebplan", "mcap", "numpy", "scipy", "pin", "eclipse-zenoh", "pydantic"):
        try:
            out[dist] = importlib_metadata.version(dist)
        except importlib_metadata.PackageNotFoundError:
            out[dist] = "not installed"
    try:
        from controller.planner import _binding

        out["kernel"] = _binding.source_digest()
    except (ImportError, OSError):  # pragma: no cover - the kernel always builds where ebplan runs
        out["kernel"] = "unknown"
    return out


def ebplan_version() -> str:
    """The installed ebplan version (``0+unknown`` when run from a tree that is not installed)."""
    try:
        return importlib_metadata.version("ebplan")
    except importlib_metadata.PackageNotFoundError:
        return "0+unknown"


class McapWriter:
    """A thread-safe MCAP writer of JSON messages on schema'd channels.

    Args:
        path: the ``.mcap`` file (its directory is created).
        library: the writing tool, stored in the header (e.g. ``ebplan record 0.1.0``).
        flush_s: a chunk is closed and written at least this often [s].
    """

    def __init__(self, path: Path, library: str, flush_s: float = FLUSH_S) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=library)
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.flush_s = flush_s
        self._last_flush = time.monotonic()
        self.messages = 0
        self.closed = False

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record (values are stored as strings; dicts and lists as JSON)."""
        text = {k: v if isinstance(v, str) else json.dumps(v, allow_nan=False) for k, v in values.items()}
        with self._lock:
            self._writer.add_metadata(name, text)

    def attach(self, name: str, media_type: str, data: bytes, ns: int | None = None) -> None:
        """An attachment (e.g. the effective config)."""
        now = time.time_ns() if ns is None else ns
        with self._lock:
            self._writer.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type, data=data)

    def channel(self, topic: str, schema_name: str, metadata: dict[str, str] | None = None) -> int:
        """Registers ``topic`` with its schema (once); returns the channel id."""
        with self._lock:
            return self._channel(topic, schema_name, metadata or {})

    def _channel(self, topic: str, schema_name: str, metadata: dict[str, str]) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        ros2 = schema_name in schemas.ROS2_NAMES
        sid = self._schemas.get(schema_name)
        if sid is None:
            if ros2:
                sid = self._writer.register_schema(
                    name=schema_name, encoding="ros2msg", data=schemas.ros2_schema(schema_name)
                )
            else:
                data = json.dumps(schemas.schema(schema_name)).encode()
                sid = self._writer.register_schema(name=schema_name, encoding="jsonschema", data=data)
            self._schemas[schema_name] = sid
        cid = self._writer.register_channel(
            topic=topic, message_encoding="cdr" if ros2 else "json", schema_id=sid, metadata=metadata
        )
        self._channels[topic] = cid
        return cid

    def write(
        self,
        topic: str,
        schema_name: str,
        message: dict[str, Any],
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """One message (strict JSON; CDR on a ROS 2 channel); ``publish_time`` defaults to
        ``log_time`` (PlotJuggler plots against it)."""
        if schema_name in schemas.ROS2_NAMES:
            data = schemas.encode_ros2(schema_name, message)
        else:
            data = schemas.encode(message)
        with self._lock:
            if self.closed:
                return
            cid = self._channel(topic, schema_name, {})
            seq = self._seq.get(cid, 0)
            self._seq[cid] = seq + 1
            self._writer.add_message(
                channel_id=cid,
                log_time=log_time_ns,
                data=data,
                publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                sequence=seq,
            )
            self.messages += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_s:
                self._last_flush = now
                self._writer.flush()  # type: ignore[no-untyped-call]  # ends the chunk and flushes the stream: a kill loses < flush_s

    def close(self) -> None:
        """Summary, indexes and footer; closes the file. Idempotent."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]
            finally:
                self._fh.close()

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- reading ----------------------------------------------------------------------------------


@dataclass
class Message:
    """One message read back: topic, schema name, log time [ns] and the decoded JSON."""

    topic: str
    schema: str
    log_time_ns: int
    data: dict[str, Any]


def cdr_string(data: bytes) -> str:
    """The text of a CDR ``std_msgs/msg/String`` (ValueError if it is not one)."""
    if len(data) < 9 or data[:4] != b"\x00\x01\x00\x00":
        raise ValueError("not a little-endian CDR message")
    n = int.from_bytes(data[4:8], "little")
    if n < 1 or len(data) < 8 + n or data[8 + n - 1] != 0:
        raise ValueError("not a CDR string")
    return data[8 : 8 + n - 1].decode("utf-8")


def _decode(schema: Schema | None, channel: Channel, data: bytes) -> dict[str, Any]:
    if channel.message_encoding == "cdr" and schema is not None and schema.name == "std_msgs/msg/String":
        return {"data": cdr_string(data)}
    value: dict[str, Any] = json.loads(data)
    return value


def messages(path: Path, topics: list[str] | None = None) -> Iterator[Message]:
    """The messages of a finished file in log-time order (mcap's seeking reader, CRCs checked);
    a ROS 2 ``std_msgs/msg/String`` as ``{"data": text}``."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for schema, channel, msg in reader.iter_messages(topics=topics, log_time_order=True):
            yield Message(
                channel.topic, schema.name if schema else "", msg.log_time, _decode(schema, channel, msg.data)
            )


def read_metadata(path: Path) -> dict[str, dict[str, str]]:
    """The metadata records by name."""
    with open(path, "rb") as fh:
        return {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}


def read_attachments(path: Path) -> dict[str, bytes]:
    """The attachments by name."""
    with open(path, "rb") as fh:
        return {a.name: bytes(a.data) for a in make_reader(fh).iter_attachments()}


@dataclass
class CheckReport:
    """What :func:`check` found."""

    path: Path
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, str] = field(default_factory=dict)  #: topic → schema name
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, int] = field(default_factory=dict)  #: name → bytes
    duration_s: float = 0.0
    errors: list[str] = field(default_factory=list)  #: the first problems found (at most 20)
    error_count: int = 0

    @property
    def ok(self) -> bool:
        return self.error_count == 0 and self.messages > 0

    def lines(self) -> list[str]:
        """A human summary, one line per topic."""
        out = [
            f"{self.path}: {self.messages} messages on {len(self.per_topic)} channels, "
            f"{self.duration_s:.2f} s, {self.error_count} schema errors"
        ]
        out += [f"  {topic:14} {self.schemas[topic]:22} {n:7d} messages" for topic, n in sorted(self.per_topic.items())]
        out.append(
            f"  metadata: {', '.join(sorted(self.metadata)) or 'none'}; attachments: "
            + (", ".join(f"{k} ({v} B)" for k, v in sorted(self.attachments.items())) or "none")
        )
        out += [f"  error: {e}" for e in self.errors]
        return out


def check(path: Path) -> CheckReport:
    """Reads ``path`` with mcap's seeking reader (indexes, CRCs) and validates every message
    against its channel's JSON Schema (``jsonschema``; the schema's ``$schema`` picks the draft);
    a ROS 2 channel's CDR messages are decoded."""
    import jsonschema

    report = CheckReport(path)
    validators: dict[int, Any] = {}
    first = last = None
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            report.messages += 1
            report.per_topic[channel.topic] = report.per_topic.get(channel.topic, 0) + 1
            first = msg.log_time if first is None else first
            last = msg.log_time
            if schema is not None and schema.encoding == "ros2msg" and channel.message_encoding == "cdr":
                report.schemas[channel.topic] = schema.name
                try:
                    _decode(schema, channel, msg.data)
                except (ValueError, UnicodeDecodeError) as exc:
                    _problem(report, f"{channel.topic} #{msg.sequence}: {exc}")
                continue
            if schema is None or schema.encoding != "jsonschema" or channel.message_encoding != "json":
                _problem(report, f"{channel.topic}: not a JSON channel with a JSON Schema")
                continue
            report.schemas[channel.topic] = schema.name
            v = validators.get(schema.id)
            if v is None:
                doc = json.loads(schema.data)
                v = jsonschema.validators.validator_for(doc)(doc)
                validators[schema.id] = v
            try:
                data = json.loads(msg.data)
            except ValueError as exc:
                _problem(report, f"{channel.topic} #{msg.sequence}: not JSON: {exc}")
                continue
            for err in v.iter_errors(data):
                _problem(report, f"{channel.topic} #{msg.sequence}: {err.message} at /{'/'.join(map(str, err.path))}")
        report.metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        report.attachments = {a.name: len(a.data) for a in reader.iter_attachments()}
    if first is not None and last is not None:
        report.duration_s = (last - first) / 1e9
    return report


def _problem(report: CheckReport, text: str) -> None:
    report.error_count += 1
    if len(report.errors) < 20:
        report.errors.append(text)


def recover(src: Path, dst: Path) -> int:
    """Rebuilds a finished, indexed ``dst`` from a file cut short (a killed writer): every complete
    record up to the cut, metadata and attachments included. Returns the messages kept."""
    kept = 0
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        records = StreamReader(fin, skip_magic=False).records
        writer: Writer | None = None
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        try:
            for rec in records:
                if writer is None:
                    library = getattr(rec, "library", "ebplan (recovered)")
                    writer = Writer(fout, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
                    writer.start(profile=getattr(rec, "profile", ""), library=f"{library} (recovered)")
                if isinstance(rec, Schema) and rec.id not in schema_ids:
                    schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel) and rec.id not in channel_ids:
                    channel_ids[rec.id] = writer.register_channel(
                        rec.topic, rec.message_encoding, schema_ids.get(rec.schema_id, 0), dict(rec.metadata)
                    )
                elif isinstance(rec, Metadata):
                    writer.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Attachment):
                    writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                elif isinstance(rec, McapMessage) and rec.channel_id in channel_ids:
                    writer.add_message(
                        channel_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence
                    )
                    kept += 1
        except Exception as exc:  # the cut: a truncated record, whatever the stream reader raises there
            logger.info("%s: read up to the cut (%s: %s)", src, type(exc).__name__, exc)
        if writer is None:
            raise ValueError(f"{src}: not an MCAP file (no header)")
        writer.finish()  # type: ignore[no-untyped-call]
    return kept
