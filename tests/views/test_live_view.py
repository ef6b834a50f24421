"""``ebplan view`` end to end: the demo service in a subprocess, the view (a foxglove-sdk WebSocket
server bridging its Zenoh telemetry, behind a front that accepts both Foxglove subprotocols) in
this process, and two Foxglove protocol clients — one offering only ``foxglove.sdk.v1``, one only
the older ``foxglove.websocket.v1`` — that see the channels advertised and receive valid messages
while the demo runs: the URDF on ``/robot_description`` and the whole link chain on ``/tf``, so
the 3D panel draws the arm. The view ends by itself when the service does."""

from __future__ import annotations

import asyncio
import itertools
import threading
from typing import Any

import pytest

from controller.views.channels import TOPICS
from tests.support.foxglove_ws import Session, watch
from tests.support.processes import free_port, spawn, stop, wait_for

pytestmark = pytest.mark.integration
pytest.importorskip("foxglove")

#: the frames of the demo robot's chain (tetis), parent → child, root first
TETIS_CHAIN = [
    ("world", "base_link"),
    ("base_link", "link1"),
    ("link1", "frame1"),
    ("frame1", "link2"),
    ("link2", "frame2"),
    ("frame2", "link3"),
    ("link3", "frame3"),
    ("frame3", "link4"),
    ("link4", "frame4"),
    ("frame4", "ee"),
]


def _enough(s: Session) -> bool:
    return len(s.messages.get("/planner", [])) >= 100 and all(
        t in s.messages for t in ("/task_path", "/ee_pose", "/log", "/tf", "/robot_description")
    )


async def _two_clients(url: str) -> tuple[Session, Session]:
    new, old = await asyncio.gather(
        watch(url, 30.0, until=_enough, subprotocols=["foxglove.sdk.v1"]),
        watch(url, 30.0, until=_enough, subprotocols=["foxglove.websocket.v1"]),
    )
    return new, old


def test_foxglove_clients_of_both_subprotocols_see_the_arm_and_the_view_ends_with_the_service() -> None:
    from controller.views.live import LiveView, serve

    zport = free_port()
    ready: list[LiveView] = []
    stop_view = threading.Event()
    result: dict[str, Any] = {}
    said: list[str] = []

    def run_view() -> None:
        result["stats"] = serve(
            "ebplan/tetis", [f"tcp/127.0.0.1:{zport}"], port=0, on_ready=ready.append, stop=stop_view, say=said.append
        )

    view = threading.Thread(target=run_view, daemon=True)
    view.start()
    assert wait_for(lambda: bool(ready), 10)
    # the view first, then the service: it shows the run from its first tick
    refused = asyncio.run(_offer_neither(ready[0].url))
    service = spawn("controller.cli", "run", "--set", f'telemetry.listen=["tcp/127.0.0.1:{zport}"]')
    try:
        new, old = asyncio.run(_two_clients(ready[0].url))
        out, _ = service.communicate(timeout=180)
        assert service.returncode == 0, out
        view.join(20)  # the service's liveliness token went away: the view ends by itself
        ended = not view.is_alive()
    finally:
        stop(service)
        stop_view.set()
        view.join(10)
    assert ended, "the view did not end with the service"
    assert result["stats"].ended == "service ended"
    assert said[0].startswith("waiting for the service ebplan/tetis at tcp/127.0.0.1:")
    assert "the service ebplan/tetis is up" in said
    assert said[-1] == "the service ebplan/tetis has ended"
    assert refused == 400  # no Foxglove subprotocol offered: refused, naming both
    assert new.subprotocol == "foxglove.sdk.v1"
    assert old.subprotocol == "foxglove.websocket.v1"
    for session in (new, old):
        assert session.server_info.get("name") == "ebplan view"
        assert session.topics() == TOPICS  # every channel advertised, with its schema name
        assert session.errors == []  # every message valid against the schema the server advertised
        planner = [m for _, m in session.messages["/planner"]]
        assert planner[0]["t"] == 0.0  # the run from its first tick
        assert all(b["t"] > a["t"] for a, b in itertools.pairwise(planner))
        joints = session.messages["/joints"][-1][1]
        assert len(joints["q"]) == len(joints["q_ref"]) == len(joints["e"]) == 4
        assert joints["e"] == pytest.approx([r - q for r, q in zip(joints["q_ref"], joints["q"], strict=True)])
        scene = session.messages["/task_path"][-1][1]
        assert {e["id"] for e in scene["entities"]} == {"reference", "travelled"}
        assert len(scene["entities"][0]["lines"][0]["points"]) > 100  # the reference path, in metres
        chain = session.messages["/tf"][-1][1]["transforms"]
        assert [(t["parent_frame_id"], t["child_frame_id"]) for t in chain] == TETIS_CHAIN
        names = [j["name"] for j in session.messages["/joint_states"][-1][1]["joints"]]
        assert names == ["joint1", "joint2", "joint3", "joint4"]  # the URDF's joint names
        urdf = session.messages["/robot_description"][-1][1].data  # std_msgs/msg/String, CDR
        assert '<robot name="tetis">' in urdf
        assert all(f'<link name="{child}"' in urdf for _, child in TETIS_CHAIN[1:])
    assert result["stats"].samples > 100


async def _offer_neither(url: str) -> int:
    import websockets
    from websockets.typing import Subprotocol

    try:
        async with websockets.connect(url, subprotocols=[Subprotocol("x.v1")], open_timeout=5):
            return 101
    except websockets.InvalidStatus as exc:
        return int(exc.response.status_code)
