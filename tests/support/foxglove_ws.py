"""A Foxglove WebSocket protocol client for the tests (``websockets``), as the Foxglove app talks.

foxglove-sdk accepts only the subprotocol ``foxglove.sdk.v1``; ``ebplan view``'s front accepts
that and the older ``foxglove.websocket.v1`` (the frames are the same). The server sends text
frames ``serverInfo`` and ``advertise`` (channels with id, topic, encoding, schemaName, schema);
the client subscribes; data arrive as binary frames ``0x01 | uint32 LE subscription id | uint64 LE
log time ns | payload``. A ``cdr`` channel (a ROS 2 type, ``ros2msg`` schema) is decoded with
rosbags' Jazzy store; every other message is JSON checked against its channel's JSON Schema.
"""

from __future__ import annotations

import asyncio
import json
import struct
import time
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


@dataclass
class Session:
    """What a client saw."""

    subprotocol: str | None = None
    server_info: dict[str, Any] = field(default_factory=dict)
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  #: advertised, by channel id
    messages: dict[str, list[tuple[int, Any]]] = field(default_factory=dict)  #: topic → (log ns, JSON)
    errors: list[str] = field(default_factory=list)  #: schema violations and undecodable frames

    def topics(self) -> dict[str, str]:
        return {c["topic"]: c["schemaName"] for c in self.channels.values()}


async def watch(url: str, seconds: float, until: Any = None, subprotocols: list[str] | None = None) -> Session:
    """Connects (offering ``subprotocols``, default both), subscribes to every channel advertised,
    collects for ``seconds`` (or until ``until(session)`` is true), validating each message against
    its advertised JSON Schema (a CDR message: decoded by rosbags)."""
    import jsonschema
    import websockets
    from rosbags.typesys import Stores, get_typestore
    from websockets.typing import Subprotocol

    out = Session()
    subs: dict[int, int] = {}  # subscription id → channel id
    validators: dict[int, Any] = {}
    store = get_typestore(Stores.ROS2_JAZZY)
    offered = [Subprotocol(p) for p in (subprotocols or SUBPROTOCOLS)]
    async with websockets.connect(url, subprotocols=offered, max_size=None, open_timeout=10) as ws:
        out.subprotocol = ws.subprotocol
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0 and not (until is not None and until(out)):
            try:
                frame = await asyncio.wait_for(ws.recv(), left)
            except (TimeoutError, websockets.ConnectionClosed):
                break
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get("op") == "serverInfo":
                    out.server_info = msg
                elif msg.get("op") == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        out.channels[ch["id"]] = ch
                        if ch["encoding"] == "json":
                            schema = json.loads(ch["schema"])
                            validators[ch["id"]] = jsonschema.validators.validator_for(schema)(schema)
                        sub_id = len(subs) + 1
                        subs[sub_id] = ch["id"]
                        new.append({"id": sub_id, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] != 0x01:
                continue
            sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
            ch = out.channels[subs[sub_id]]
            if ch["encoding"] == "cdr":
                try:
                    out.messages.setdefault(ch["topic"], []).append(
                        (log_ns, store.deserialize_cdr(bytes(frame[13:]), ch["schemaName"]))
                    )
                except Exception as exc:  # any decoding failure is the finding
                    out.errors.append(f"{ch['topic']}: not {ch['schemaName']} CDR: {exc}")
                continue
            try:
                data = json.loads(frame[13:])
            except ValueError as exc:
                out.errors.append(f"{ch['topic']}: not JSON: {exc}")
                continue
            out.errors += [f"{ch['topic']}: {e.message}" for e in validators[ch["id"]].iter_errors(data)]
            out.messages.setdefault(ch["topic"], []).append((log_ns, data))
    return out
