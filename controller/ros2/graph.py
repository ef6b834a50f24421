"""ROS 2 names and rmw_zenoh's graph: topic names, data keys, liveliness tokens, QoS, attachments.

rmw_zenoh (ROS 2 Jazzy over Zenoh; its ``liveliness_utils.cpp``, ``qos.cpp``,
``rmw_publisher_data.cpp``) maps a publisher onto:

- a data key ``<domain>/<topic without its leading slash>/<pkg>::msg::dds_::<Type>_/<RIHS01 hash>``;
- a liveliness token ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/MP/<enclave>/<namespace>/<node>/<topic>/
  <type>/<hash>/<qos>`` (every ``/`` inside a name replaced by ``%``; the node has an ``NN`` token
  ending at the node name), which is what ``ros2 topic list`` and ``ros2 node list`` read;
- on every sample a 33-byte attachment: int64 sequence number (from 1), int64 source timestamp
  [ns since the epoch], the byte 0x10 and the 16-byte publisher GID (zenoh-ext's serialisation of
  ``(int64, int64, uint8[16])``, little endian).

The QoS chunk lists reliability, durability, history,depth, deadline, lifespan and liveliness,
each left empty where it equals rmw_zenoh's default (reliable, volatile, keep-last 42, infinite
durations, automatic). rmw_zenoh derives the GID from an XXH3-128 hash of the token; ours is a
BLAKE2b-128 of it (equally unique; subscribers only copy it into the message info).

Names follow ROS 2's rules (``rmw_validate_*``): tokens of letters, digits and ``_`` that do not
start with a digit, separated by ``/``; a relative topic name is put under the namespace, ``~``
under the node.
"""

from __future__ import annotations

import hashlib
import re
import struct
from dataclasses import dataclass

from controller.ros2.messages import TYPE_HASHES, dds_name

ADMIN_SPACE = "@ros2_lv"
#: ROS 2's domain ids: 0..232 (the highest whose DDS ports fit in 16 bits; 0..101 avoid Linux's
#: ephemeral ports; rmw_zenoh itself only puts the number in its keys)
DOMAIN_ID_MAX = 232

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

# rmw's QoS enums (rmw/types.h)
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
#: rmw_zenoh's defaults (qos.cpp): a field equal to these is left empty in the token
DEFAULT_RELIABILITY, DEFAULT_DURABILITY, DEFAULT_HISTORY, DEFAULT_DEPTH = RELIABLE, VOLATILE, KEEP_LAST, 42


class RosNameError(ValueError):
    """A ROS 2 name that ROS would refuse (the message says which rule)."""


def _check_tokens(name: str, what: str) -> None:
    for token in name.strip("/").split("/"):
        if not token:
            raise RosNameError(f"{what} {name!r}: an empty token ('//' or a trailing '/')")
        if not _TOKEN.match(token):
            raise RosNameError(
                f"{what} {name!r}: token {token!r} must be letters, digits and '_', not starting with a digit"
            )


def check_namespace(namespace: str) -> str:
    """``/`` or ``/a/b``; raises RosNameError."""
    if namespace == "/":
        return namespace
    if not namespace.startswith("/") or namespace.endswith("/"):
        raise RosNameError(f"namespace {namespace!r}: starts with '/' and does not end with one ('/' for none)")
    _check_tokens(namespace, "namespace")
    return namespace


def check_node_name(node: str) -> str:
    """One token; raises RosNameError."""
    if not _TOKEN.match(node):
        raise RosNameError(f"node name {node!r}: letters, digits and '_', not starting with a digit, no '/'")
    return node


def resolve_topic(name: str, namespace: str, node: str) -> str:
    """The fully qualified topic name: ``/x`` as is, ``x`` under the namespace, ``~/x`` under the
    node (``<namespace>/<node>/x``); raises RosNameError."""
    if not name:
        raise RosNameError("topic name: empty")
    base = namespace.rstrip("/")
    if name == "~" or name.startswith("~/"):
        full = f"{base}/{node}{name[1:]}"
    elif name.startswith("/"):
        full = name
    else:
        full = f"{base}/{name}"
    if full.endswith("/") or "~" in full[1:]:
        raise RosNameError(f"topic name {name!r}: '~' only as the first character, no trailing '/'")
    _check_tokens(full, "topic name")
    return full


def mangle(name: str) -> str:
    """A name as one key chunk: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


@dataclass(frozen=True)
class Qos:
    """The QoS a publisher offers (what rmw_zenoh's token and rosbag2's metadata carry)."""

    depth: int = 10
    transient_local: bool = False
    reliable: bool = True

    @property
    def durability(self) -> int:
        return TRANSIENT_LOCAL if self.transient_local else VOLATILE

    @property
    def reliability(self) -> int:
        return RELIABLE if self.reliable else BEST_EFFORT

    def keyexpr(self) -> str:
        """rmw_zenoh's ``qos_to_keyexpr``: ``<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan
        s>,<ns>:<liveliness>,<lease s>,<ns>``, defaults left empty."""

        def field(value: int, default: int) -> str:
            return "" if value == default else str(value)

        return (
            f"{field(self.reliability, DEFAULT_RELIABILITY)}:{field(self.durability, DEFAULT_DURABILITY)}:"
            f"{field(KEEP_LAST, DEFAULT_HISTORY)},{field(self.depth, DEFAULT_DEPTH)}:,:,:,,"
        )


def data_key(domain: int, topic: str, typename: str) -> str:
    """rmw_zenoh's key of a topic's samples."""
    return f"{domain}/{topic.strip('/')}/{dds_name(typename)}/{TYPE_HASHES[typename]}"


@dataclass(frozen=True)
class Node:
    """A ROS 2 node in the rmw_zenoh graph: domain, enclave, namespace, name."""

    domain: int
    namespace: str = "/"
    name: str = "ebplan"
    enclave: str = "/"

    def token(self, zid: str, nid: int = 0) -> str:
        """The node's ``NN`` liveliness token."""
        return "/".join((ADMIN_SPACE, str(self.domain), zid, str(nid), str(nid), "NN", *self._names()))

    def publisher_token(self, zid: str, eid: int, topic: str, typename: str, qos: Qos, nid: int = 0) -> str:
        """A publisher's ``MP`` liveliness token."""
        topic_chunks = (mangle(topic), mangle(dds_name(typename)), mangle(TYPE_HASHES[typename]), qos.keyexpr())
        return "/".join((ADMIN_SPACE, str(self.domain), zid, str(nid), str(eid), "MP", *self._names(), *topic_chunks))

    def _names(self) -> tuple[str, str, str]:
        return mangle(self.enclave), mangle(self.namespace), mangle(self.name)


def gid(token: str) -> bytes:
    """The 16-byte publisher GID, derived from its liveliness token (unique per entity)."""
    return hashlib.blake2b(token.encode(), digest_size=16).digest()


_ATTACHMENT = struct.Struct("<qqB")


def attachment(sequence: int, source_ns: int, publisher_gid: bytes) -> bytes:
    """rmw_zenoh's sample attachment (33 bytes)."""
    return _ATTACHMENT.pack(sequence, source_ns, len(publisher_gid)) + publisher_gid


def parse_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp [ns], GID) of an attachment; ValueError if malformed."""
    if len(data) != 33 or data[16] != 16:
        raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes)")
    seq, ns, _ = _ATTACHMENT.unpack_from(data)
    return seq, ns, bytes(data[17:])
