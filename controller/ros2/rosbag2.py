"""rosbag2 directories: ``metadata.yaml`` + one MCAP file of CDR messages with ``ros2msg`` schemas.

What ``ros2 bag record -s mcap`` writes on Jazzy, so ``ros2 bag play``/``info``, Foxglove and
rosbags open it: the MCAP file ``<dir>/<dir name>_0.mcap`` (profile ``ros2``; a schema per type,
encoding ``ros2msg``, the definition with its dependencies; a channel per topic, message
encoding ``cdr``, channel metadata ``offered_qos_profiles`` and ``topic_type_hash``; ZSTD chunks
closed at least every :data:`FLUSH_S`; a ``rosbag2`` metadata record) and ``metadata.yaml``
(bag format version 9: topics with types, QoS, RIHS01 hashes and message counts, start and
duration). ``metadata.yaml`` is written when the bag is closed; a writer killed before that
leaves an MCAP file ``ros2 bag reindex`` (or :func:`controller.views.mcap_file.recover`) restores.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer

from controller.ros2 import messages
from controller.ros2.graph import Qos

BAG_VERSION = 9
FLUSH_S = 1.0
CHUNK_SIZE = 256 * 1024
#: rmw's infinite duration (RMW_DURATION_INFINITE) as rosbag2 writes it
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_profiles(qos: Qos) -> list[dict[str, Any]]:
    """``offered_qos_profiles`` of one publisher (rosbag2 v9: names, not enum numbers)."""
    return [
        {
            "history": "keep_last",
            "depth": qos.depth,
            "reliability": "reliable" if qos.reliable else "best_effort",
            "durability": "transient_local" if qos.transient_local else "volatile",
            "deadline": dict(INFINITE),
            "lifespan": dict(INFINITE),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE),
            "avoid_ros_namespace_conventions": False,
        }
    ]


def to_yaml(value: Any, indent: int = 0) -> str:
    """A small YAML emitter for metadata.yaml (mappings, lists, strings, numbers, booleans, None);
    strings are JSON-quoted, which YAML reads as they are."""
    pad = " " * indent
    if isinstance(value, Mapping):
        if not value:
            return "{}"
        lines = []
        for k, v in value.items():
            if isinstance(v, Mapping | list) and v:
                lines.append(f"{pad}{k}:\n{to_yaml(v, indent + 2)}")
            else:
                lines.append(f"{pad}{k}: {to_yaml(v)}")
        return "\n".join(lines)
    if isinstance(value, list):
        if not value:
            return "[]"
        lines = []
        for item in value:
            text = to_yaml(item, indent + 2)
            if isinstance(item, Mapping) and item:
                lines.append(f"{pad}- {text[indent + 2 :]}")
            else:
                lines.append(f"{pad}- {text.strip()}")
        return "\n".join(lines)
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(str(value))


@dataclass
class _Topic:
    name: str
    typename: str
    qos: Qos
    channel: int
    count: int = 0


class Rosbag2Writer:
    """Writes one rosbag2 directory.

    Args:
        directory: the bag directory (created; it must not exist, or be empty).
        library: the writing tool, in the MCAP header.
        custom_data: ``custom_data`` of metadata.yaml (strings).
    """

    def __init__(self, directory: Path, library: str = "ebplan", custom_data: Mapping[str, str] | None = None) -> None:
        if directory.exists() and (not directory.is_dir() or any(directory.iterdir())):
            raise FileExistsError(f"{directory} exists and is not an empty directory")
        directory.mkdir(parents=True, exist_ok=True)
        self.directory = directory
        self.mcap_path = directory / f"{directory.name}_0.mcap"
        self._fh: IO[bytes] = open(self.mcap_path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library=library)
        self._schemas: dict[str, int] = {}
        self._topics: dict[str, _Topic] = {}
        self._lock = threading.Lock()
        self._last_flush = time.monotonic()
        self.custom_data = dict(custom_data or {})
        self.first_ns: int | None = None
        self.last_ns = 0
        self.messages = 0
        self.closed = False

    def topic(self, name: str, typename: str, qos: Qos) -> None:
        """Declares a topic (once; its type's schema with it)."""
        with self._lock:
            if name in self._topics:
                return
            sid = self._schemas.get(typename)
            if sid is None:
                sid = self._writer.register_schema(
                    name=typename, encoding="ros2msg", data=messages.schema_text(typename).encode()
                )
                self._schemas[typename] = sid
            cid = self._writer.register_channel(
                topic=name,
                message_encoding="cdr",
                schema_id=sid,
                metadata={
                    "offered_qos_profiles": to_yaml(qos_profiles(qos)),
                    "topic_type_hash": messages.TYPE_HASHES[typename],
                },
            )
            self._topics[name] = _Topic(name, typename, qos, cid)

    def write(self, name: str, data: bytes, log_ns: int) -> None:
        """One CDR message on a declared topic, received at ``log_ns`` [ns since the epoch]."""
        with self._lock:
            if self.closed:
                return
            topic = self._topics[name]
            self._writer.add_message(
                channel_id=topic.channel, log_time=log_ns, data=data, publish_time=log_ns, sequence=topic.count
            )
            topic.count += 1
            self.messages += 1
            self.first_ns = log_ns if self.first_ns is None else min(self.first_ns, log_ns)
            self.last_ns = max(self.last_ns, log_ns)
            now = time.monotonic()
            if now - self._last_flush >= FLUSH_S:
                self._last_flush = now
                self._writer.flush()  # type: ignore[no-untyped-call]  # a kill loses < FLUSH_S

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic."""
        with self._lock:
            return {t.name: t.count for t in self._topics.values()}

    def metadata(self) -> dict[str, Any]:
        """metadata.yaml's ``rosbag2_bagfile_information``."""
        start = self.first_ns or 0
        duration = max(0, self.last_ns - start) if self.first_ns is not None else 0
        return {
            "version": BAG_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.messages,
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.typename,
                        "serialization_format": "cdr",
                        "offered_qos_profiles": qos_profiles(t.qos),
                        "type_description_hash": messages.TYPE_HASHES[t.typename],
                    },
                    "message_count": t.count,
                }
                for t in self._topics.values()
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.mcap_path.name],
            "files": [
                {
                    "path": self.mcap_path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": self.messages,
                }
            ],
            "custom_data": self.custom_data or None,
            "ros_distro": "jazzy",
        }

    def close(self) -> None:
        """Finishes the MCAP file (summary, indexes) and writes metadata.yaml. Idempotent."""
        with self._lock:
            if self.closed:
                return
            self.closed = True
            info = self.metadata()
            try:
                self._writer.add_metadata("rosbag2", {"serialized_metadata": to_yaml(info)})
                self._writer.finish()  # type: ignore[no-untyped-call]
            finally:
                self._fh.close()
            tmp = self.directory / "metadata.yaml.tmp"
            tmp.write_text(to_yaml({"rosbag2_bagfile_information": info}) + "\n", encoding="utf-8")
            tmp.replace(self.directory / "metadata.yaml")

    def abort(self) -> None:
        """Closes and removes the bag (nothing worth keeping was written)."""
        with self._lock:
            self.closed = True
            try:
                self._fh.close()
            finally:
                for p in self.directory.iterdir():
                    p.unlink()
                self.directory.rmdir()

    def __enter__(self) -> Rosbag2Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
