"""Driver in this process, simulated drives in another, through the 127.0.0.1 socketcand hub."""

from __future__ import annotations

import asyncio
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.bus import BusSpec, open_bus
from drivers.cia402 import State
from drivers.epos2 import Epos2Axes
from drivers.errors import BusError
from sim.devices.socketcand_hub import SocketcandHub
from tests.support.can_rig import NODE_IDS, SYNC_S, axes_config, run

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def _spawn(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", *args],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )


@pytest.fixture
def hub_port() -> Iterator[int]:
    """A hub in its own process; yields its port."""
    proc = _spawn("sim.devices.socketcand_hub", "--port", "0")
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().split()
        assert line[:2] == ["listening", "127.0.0.1"], line
        yield int(line[2])
    finally:
        proc.terminate()
        proc.wait(5)
        if proc.stdout:
            proc.stdout.close()
        if proc.stdin:
            proc.stdin.close()


def test_driver_and_simulated_drives_in_separate_processes(hub_port: int) -> None:
    nodes = [str(n) for n in NODE_IDS]
    sim = _spawn(
        "sim.devices.epos2", "--interface", "socketcand", "--port", str(hub_port),
        "--channel", "can0", "--gear", "100", "--nodes", *nodes,
    )  # fmt: skip
    try:
        assert sim.stdout is not None
        assert sim.stdout.readline().strip() == "ready"

        async def body() -> None:
            bus = open_bus(BusSpec(interface="socketcand", channel="can0", port=hub_port))
            axes = Epos2Axes(axes_config(consumer_heartbeat_ms=200), bus, SYNC_S)
            try:
                await axes.start()
                await axes.enable()
                due = time.monotonic()
                for _ in range(40):
                    axes.tick([0.5, 0.5, -0.5, 0.0])
                    due += 0.02
                    await asyncio.sleep(max(0.0, due - time.monotonic()))
                np.testing.assert_allclose(axes.feedback.qd_rad_s, [0.5, 0.5, -0.5, 0], atol=0.05)
                await axes.disable()
                assert axes.states() == (State.SWITCH_ON_DISABLED,) * 4
            finally:
                await axes.close()

        run(body(), timeout_s=30)
    finally:
        if sim.stdin:
            sim.stdin.close()
        sim.wait(10)
        if sim.stdout:
            sim.stdout.close()
    assert sim.returncode == 0


def test_hub_relays_frames_between_clients_in_process() -> None:
    loop = asyncio.new_event_loop()
    hub = SocketcandHub()
    port_box: list[int] = []
    ready = threading.Event()

    def serve() -> None:
        asyncio.set_event_loop(loop)
        port_box.append(loop.run_until_complete(hub.start(0)))
        ready.set()
        loop.run_forever()
        loop.run_until_complete(hub.stop())
        loop.close()

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    assert ready.wait(5)
    spec = BusSpec(interface="socketcand", channel="can0", port=port_box[0])
    try:
        with (
            open_bus(spec) as a,
            open_bus(spec) as b,
            open_bus(BusSpec(interface="socketcand", channel="other", port=port_box[0])) as c,
        ):
            a.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
            a.send(can.Message(arbitration_id=0x1ABCDE, data=b"\x01\xff", is_extended_id=True))
            m1 = b.recv(2.0)
            m2 = b.recv(2.0)
            assert m1 is not None
            assert m2 is not None
            assert (m1.arbitration_id, bytes(m1.data), m1.is_extended_id) == (0x080, b"", False)
            assert (m2.arbitration_id, bytes(m2.data), m2.is_extended_id) == (
                0x1ABCDE, b"\x01\xff", True,
            )  # fmt: skip
            assert a.recv(0.1) is None  # no echo to the sender
            assert c.recv(0.1) is None  # other channel
    finally:
        loop.call_soon_threadsafe(loop.stop)
        t.join(5)
    assert hub.stats.relayed == 2
    assert hub.stats.malformed == 0


def test_frames_arriving_with_the_servers_last_ok_are_kept_not_a_failed_handshake() -> None:
    """A busy bus: the server's rawmode ``< ok >`` and the first relayed frames share one read.
    python-can's client refused that connection ("Expected '< ok >' got: '< ok >< frame …'"); ours
    keeps the frames, in order, a partial one completed by the next read."""
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]

    def serve() -> None:
        conn, _ = server.accept()  # open_bus's probe: connects and closes
        conn.close()
        conn, _ = server.accept()
        with conn:
            conn.sendall(b"< hi >")
            assert conn.recv(64) == b"< open can0 >"
            conn.sendall(b"< ok >")
            assert conn.recv(64) == b"< rawmode >"
            conn.sendall(b"< ok >< frame 702 1.000000 05 >< frame 080 1.010000  >< frame 181 1.02")
            time.sleep(0.1)
            conn.sendall(b"0000 3701 >")
            time.sleep(0.5)

    t = threading.Thread(target=serve, daemon=True)
    t.start()
    try:
        with open_bus(BusSpec(interface="socketcand", channel="can0", port=port)) as bus:
            got = [bus.recv(1.0) for _ in range(3)]
    finally:
        t.join(2)
        server.close()
    assert [(m.arbitration_id, bytes(m.data)) for m in got if m is not None] == [
        (0x702, b"\x05"),
        (0x080, b""),
        (0x181, b"\x37\x01"),
    ]


def test_a_server_that_accepts_and_says_nothing_is_a_bus_error_not_a_hang() -> None:
    """python-can's client waits for ever for ``< hi >``; ours gives up after connect_timeout_s."""
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    outcome: list[BaseException | None] = []

    def connect() -> None:
        try:
            open_bus(BusSpec(interface="socketcand", channel="can0", port=port, connect_timeout_s=0.5)).shutdown()
            outcome.append(None)
        except BaseException as exc:  # handed to the test thread
            outcome.append(exc)

    t = threading.Thread(target=connect, daemon=True)  # a hang must fail the test, not stall it
    t0 = time.monotonic()
    t.start()
    t.join(5.0)
    took = time.monotonic() - t0
    server.close()
    assert outcome, "open_bus hung on a silent server"
    assert isinstance(outcome[0], BusError), outcome
    assert "did not answer '< hi >' within 0.5 s" in str(outcome[0])
    assert took < 2.0
