"""The daemon's (and ``ebplan run``'s) ROS 2 node: what :class:`controller.telemetry.Telemetry`
declares on its Zenoh session and publishes from its publisher thread.

Pure: no Zenoh here. :class:`Ros2Node` knows the topics (their keys, QoS, liveliness tokens,
GIDs and sequence numbers) and turns each telemetry sample into ``(topic, payload, attachment)``;
the telemetry module declares the publishers and tokens and puts the bytes. The encoding runs in
the telemetry publisher thread, never in the control tick (the tick only appends to the
telemetry buffer).

QoS, as the ROS packages that publish these topics offer them: ``/joint_states`` reliable,
volatile, depth 10 (joint_state_broadcaster); ``/tf`` depth 100 (tf2's dynamic broadcaster);
``/robot_description`` reliable, transient local, depth 1 (robot_state_publisher: a late
subscriber gets the URDF from the publisher's cache, and it is re-published every
:data:`RELATCH_S` for subscribers that do not ask); ``~/controller_state`` depth 10.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from controller.ros2 import graph
from controller.ros2.robot import RobotDescription
from controller.ros2.translate import CONTROLLER_STATE, JOINT_STATES, ROBOT_DESCRIPTION, ROLES, TF, Ros2Translator

#: ``/robot_description`` is published again this often [s]
RELATCH_S = 5.0

QOS: dict[str, graph.Qos] = {
    JOINT_STATES: graph.Qos(depth=10),
    TF: graph.Qos(depth=100),
    ROBOT_DESCRIPTION: graph.Qos(depth=1, transient_local=True),
    CONTROLLER_STATE: graph.Qos(depth=10),
}


@dataclass
class Ros2Topic:
    """One publisher of the node."""

    role: str
    name: str  #: fully qualified topic name
    typename: str
    qos: graph.Qos
    key: str  #: rmw_zenoh data key
    eid: int  #: entity id within the node (the node is 0)
    token: str = ""  #: the MP liveliness token (known once bound to a session's zid)
    gid: bytes = b""
    sequence: int = 0  #: the last sequence number sent (rmw_zenoh starts at 1)
    published: int = 0


@dataclass
class Ros2Node:
    """A ROS 2 node on rmw_zenoh's graph publishing the translator's messages.

    Args:
        node: domain, namespace and name.
        topics: role → fully qualified topic name (:data:`controller.ros2.translate.ROLES`).
        translator: the samples → messages translator.
    """

    node: graph.Node
    topics_by_role: Mapping[str, str]
    translator: Ros2Translator
    relatch_s: float = RELATCH_S
    topics: list[Ros2Topic] = field(init=False)
    node_token: str = field(init=False, default="")
    _lock: threading.Lock = field(init=False, default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.topics = [
            Ros2Topic(role, name, ROLES[role], QOS[role], graph.data_key(self.node.domain, name, ROLES[role]), eid)
            for eid, (role, name) in enumerate(self.topics_by_role.items(), start=1)
        ]
        self._by_role = {t.role: t for t in self.topics}

    def bind(self, zid: str) -> list[str]:
        """The liveliness tokens (node first) for the Zenoh session ``zid``; sets each topic's
        token and GID."""
        self.node_token = self.node.token(zid)
        for t in self.topics:
            t.token = self.node.publisher_token(zid, t.eid, t.name, t.typename, t.qos)
            t.gid = graph.gid(t.token)
        return [self.node_token, *(t.token for t in self.topics)]

    def _stamp(self, topic: Ros2Topic, ns: int) -> bytes:
        with self._lock:  # one publisher thread, but a relatch may come from another
            topic.sequence += 1
            topic.published += 1
            return graph.attachment(topic.sequence, ns, topic.gid)

    def encode(self, stream: str, fields: Mapping[str, Any], ns: int) -> list[tuple[Ros2Topic, bytes, bytes]]:
        """(topic, CDR payload, attachment) of every message of one telemetry sample."""
        out = []
        for role, payload in self.translator.sample(stream, fields, ns):
            topic = self._by_role.get(role)
            if topic is not None:
                out.append((topic, payload, self._stamp(topic, ns)))
        return out

    def latched(self, ns: int) -> list[tuple[Ros2Topic, bytes, bytes]]:
        """The ``/robot_description`` message (at start, then every :data:`RELATCH_S`)."""
        topic = self._by_role.get(ROBOT_DESCRIPTION)
        if topic is None:
            return []
        return [(topic, self.translator.robot_description(), self._stamp(topic, ns))]


def resolved_topics(ros2: Any) -> dict[str, str]:
    """role → fully qualified name of a ``telemetry.ros2`` config (its names already checked)."""
    return {role: graph.resolve_topic(getattr(ros2.topics, role), ros2.namespace, ros2.node) for role in ROLES}


def ros2_node(cfg: Any) -> Ros2Node | None:
    """The node of a :class:`controller.config.ServiceConfig` with ``telemetry.ros2.enabled``, else
    None. Raises :class:`controller.ros2.robot.DescriptionError` (a ValueError naming the key)
    when the robot's URDF cannot be published."""
    from controller.ros2.translate import effort_scale

    ros2 = cfg.telemetry.ros2
    if not ros2.enabled:
        return None
    description = RobotDescription.of(cfg.robot)
    translator = Ros2Translator(description, cfg.lifted.dt_s, effort_scale(cfg))
    return Ros2Node(graph.Node(ros2.domain_id, ros2.namespace, ros2.node), resolved_topics(ros2), translator)
