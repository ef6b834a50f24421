"""``ebplan view`` end to end: the demo service in a subprocess, the view (a foxglove-sdk WebSocket
server bridging its Zenoh telemetry) in this process, and a Foxglove protocol client that sees the
channels advertised and receives valid messages while the demo runs."""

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


def _enough(s: Session) -> bool:
    return (
        len(s.messages.get("/planner", [])) >= 100
        and "/task_path" in s.messages
        and "/ee_pose" in s.messages
        and "/log" in s.messages
    )


def test_a_foxglove_client_sees_the_channels_and_receives_the_demo() -> None:
    from controller.views.live import LiveView, serve

    zport = free_port()
    ready: list[LiveView] = []
    stop_view = threading.Event()
    result: dict[str, Any] = {}

    def run_view() -> None:
        result["stats"] = serve(
            "ebplan/tetis", [f"tcp/127.0.0.1:{zport}"], port=0, on_ready=ready.append, stop=stop_view
        )

    view = threading.Thread(target=run_view, daemon=True)
    view.start()
    assert wait_for(lambda: bool(ready), 10)
    # the view first, then the service: it shows the run from its first tick
    service = spawn("controller.cli", "run", "--set", f'telemetry.listen=["tcp/127.0.0.1:{zport}"]')
    try:
        session = asyncio.run(watch(ready[0].url, 30.0, until=_enough))
    finally:
        stop(service)
        stop_view.set()
        view.join(10)
    assert session.subprotocol == "foxglove.sdk.v1"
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
    assert result["stats"].samples > 100
