"""The whole CAN bus goes silent mid-path, end to end (service, simulated drives, hub: three
processes, see :mod:`tests.support.processes`).

Two ways: the socketcand hub is killed (every connection to it is reset: the service's sends
fail, the drives' process loses its bus too), or the hub is muted (connections stay open, sends
succeed, no frame reaches anyone: a cut cable as both sides see it). Either way the service must
detect it, stop, try to disable, exit 1 with a message naming the bus within a bounded time and
write its outputs; the drives, which hear no host heartbeat any more, must quick-stop into FAULT
through their consumer heartbeat (0x1016) and end at rest.

The times (fault → the service's "stopping" status on Zenoh, fault → service exit, fault →
every drive in FAULT and at rest) are printed (``pytest -s``) for docs/faults.md.
"""

from __future__ import annotations

import asyncio
import socket
import sys
import threading
import time
from typing import Any

import can
import pytest

from drivers.bus import BusSpec, open_bus
from drivers.epos2 import AxisConfig, Epos2Axes, Epos2Config
from drivers.errors import DriveError, DriveLostError
from sim.devices.epos2 import SimAxisConfig, SimEpos2Set
from tests.support.processes import Rig, Watcher, wait_for

pytestmark = pytest.mark.integration
CONSUMER_S = 0.25  # drives.consumer_heartbeat_ms of the e2e config (the default)
HB_TIMEOUT_S = 0.35  # drives.drive_heartbeat_timeout_s (the default)
PERIOD_S = 0.02  # lifted.dt_s
DETECT_SLACK_S = 0.5  # a loaded 2-core machine: Zenoh delivery, late ticks
EXIT_SLACK_S = 3.0  # + disable attempt, close, telemetry stop, outputs, interpreter exit
REST_BOUND_S = CONSUMER_S + 1.25  # consumer timeout + quick-stop ramp + report period + load


def _start_watched(rig: Rig) -> list[tuple[float, dict[str, Any]]]:
    """Start the service with a watcher that timestamps every status sample on arrival."""
    statuses: list[tuple[float, dict[str, Any]]] = []

    def on_sample(stream: str, payload: dict[str, Any]) -> None:
        if stream == "status":
            statuses.append((time.monotonic(), payload))

    # the setpoint guard's tracking bound widened: on a muted bus the frozen feedback would trip
    # it (0.3 rad at ~1.2 rad/s) about when the driver names the silent bus; this test is the driver's
    rig.start("--set", "guard.tracking_error_rad=1.0", watch=False)
    rig.watcher = Watcher(rig.zport, on_sample=on_sample)
    return statuses


@pytest.mark.parametrize("how", ["hub-killed", "hub-muted"])
def test_bus_silent_mid_path_stops_the_service_and_the_drives(rig: Rig, how: str) -> None:
    statuses = _start_watched(rig)
    rig.wait_s(0.2)
    assert not rig.at_rest()  # the robot is moving
    assert rig.report()["bus_error"] is None
    t_fault = time.monotonic()
    if how == "hub-killed":
        rig.kill_hub()
    else:
        assert rig.hub_command("mute") == "muted"

    # watch both ends at once: the service exiting, and every drive (no host heartbeat → EMCY
    # 0x8130 → quick stop → FAULT) at rest
    assert rig.proc is not None
    t_exit = t_rest = None
    while (t_exit is None or t_rest is None) and time.monotonic() - t_fault < 20.0:
        now = time.monotonic() - t_fault
        if t_exit is None and rig.proc.poll() is not None:
            t_exit = now
        if t_rest is None and all(d["state"] == "FAULT" for d in rig.drives()) and rig.at_rest():
            t_rest = now
        time.sleep(0.005)
    assert t_rest is not None, rig.report()
    code, out = rig.finish(10)  # a service that hangs fails here (or just above)
    assert t_exit is not None, out
    stopping = [t for t, p in statuses if p["state"] == "stopping"]
    assert stopping, statuses
    t_detect = stopping[0] - t_fault
    sys.stdout.write(
        f"\n{how}: stopping status after {t_detect:.3f} s, service exit after {t_exit:.3f} s, "
        f"every drive FAULT and at rest after {t_rest:.3f} s\n"
    )
    assert code == 1, out
    # the CLI's last line: run() returned (an untyped exception would have ended the process
    # before it, as a BrokenPipeError out of tick() once did)
    last = next(line for line in reversed(out.strip().splitlines()) if line.startswith(("NOT completed", "completed")))
    cause = "CAN bus lost" if how == "hub-killed" else "CAN bus silent"
    assert last.startswith(f"NOT completed: drive fault: {cause}"), out
    assert t_detect < HB_TIMEOUT_S + DETECT_SLACK_S, (t_detect, out)
    assert t_exit < HB_TIMEOUT_S + EXIT_SLACK_S, (t_exit, out)
    summary = rig.summary()
    assert not summary["completed"]
    assert summary["reason"].startswith(f"drive fault: {cause}"), summary["reason"]
    assert not summary["axes_disabled"]  # nothing can be confirmed on a silent bus
    assert rig.trace_rows() == summary["ticks"] > 0
    assert "disable after stop" in out  # it tried, and said why it could not
    assert rig.notify is not None
    assert any("STOPPING=1" in m for m in rig.notify.messages), rig.notify.messages

    report = rig.report()
    assert report["errors"] == 0, report  # nothing raised in the simulator's physics thread
    for d in report["drives"]:
        assert d["error_code"] == 0x8130, d
        assert 0x8130 in d["emcy"], d
        assert CONSUMER_S <= d["heartbeat_fault_latency_s"] <= CONSUMER_S + PERIOD_S + 0.15, d
    assert t_rest < REST_BOUND_S, report
    if how == "hub-killed":
        # the drives' own connection is gone too: they noticed, and still stopped
        assert report["bus_error"] is not None, report
        assert rig.sim.poll() is None  # the simulator survived the loss of its bus
        t0 = report["t"]
        assert wait_for(lambda: rig.report()["t"] > t0, 2.0)  # and keeps reporting
    else:
        assert report["bus_error"] is None, report  # the connection never broke
        assert report["send_failures"] == 0, report


def test_socketcand_client_reports_the_server_closing_the_connection() -> None:
    """python-can's own client reads the end of the stream as "no frame" (its receive thread would
    spin on a dead socket); :class:`drivers.bus.SocketcandBus` raises instead."""
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]

        def serve() -> None:
            while True:
                conn, _ = server.accept()
                with conn:
                    try:
                        conn.sendall(b"< hi >")
                        time.sleep(0.05)  # one handshake reply per client recv
                        if not conn.recv(256):  # drivers.bus's connection probe: closed at once
                            continue
                    except OSError:
                        continue
                    for reply in (b"< ok >", b"< ok >"):
                        conn.sendall(reply)
                        time.sleep(0.05)
                        conn.recv(256)  # rawmode, then the client's first frame; then close
                    return

        t = threading.Thread(target=serve, daemon=True)
        t.start()
        bus = open_bus(BusSpec(interface="socketcand", channel="can0", port=port))
        try:
            bus.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
            t.join(5)
            t0 = time.monotonic()
            with pytest.raises(can.CanError, match="closed by the socketcand server"):
                bus.recv(2.0)
            assert time.monotonic() - t0 < 1.0  # at once, not after the receive timeout
        finally:
            bus.shutdown()


# -- in process: the driver's classification of a silent bus (python-can virtual bus) ---------
def _axes_config() -> Epos2Config:
    return Epos2Config(
        axes=tuple(AxisConfig(node_id=n, gear_ratio=100.0) for n in (1, 2, 3, 4)),
        consumer_heartbeat_ms=200,
        producer_heartbeat_ms=50,
        drive_heartbeat_timeout_s=0.3,
        master_listen_s=0.0,
    )


async def _tick_until_error(axes: Epos2Axes, limit_s: float) -> tuple[DriveError | None, float]:
    """Ticks at 50 Hz on absolute due times until a DriveError (returned with its time)."""
    due = t0 = time.monotonic()
    while time.monotonic() - t0 < limit_s:
        try:
            axes.tick([1.0, 0.5, -0.5, 0.0])
        except DriveError as exc:
            return exc, time.monotonic()
        due += PERIOD_S
        await asyncio.sleep(max(0.0, due - time.monotonic()))
    return None, time.monotonic()


def test_in_process_a_silent_bus_is_named_and_disable_and_close_do_not_wait(request: pytest.FixtureRequest) -> None:
    """The drives' side of the bus goes (their bus is shut down) while the loop keeps ticking:
    "CAN bus silent" (not one axis), within the heartbeat timeout; disable() and close() return
    at once instead of waiting out the ramp, state and SDO timeouts (3 s + 2 × 1 s + 4 × 0.3 s)."""
    spec = BusSpec(interface="virtual", channel=f"vcan-bus-silent-{request.node.name}")
    cfg = _axes_config()

    async def body() -> None:
        sim = SimEpos2Set(open_bus(spec), [SimAxisConfig(a.node_id, a.gear_ratio) for a in cfg.axes])
        sim.start()
        axes = Epos2Axes(cfg, open_bus(spec), PERIOD_S)
        sim_stopped = False
        try:
            await axes.start()
            await axes.enable()
            err, _ = await _tick_until_error(axes, 0.5)
            assert err is None, err
            sim.stop()
            sim_stopped = True
            t_cut = time.monotonic()
            err, t_err = await _tick_until_error(axes, 3.0)
            assert isinstance(err, DriveLostError), err
            assert str(err).startswith("CAN bus silent: no frame from any of the 4 drives"), err
            assert cfg.drive_heartbeat_timeout_s / 2 < t_err - t_cut < cfg.drive_heartbeat_timeout_s + 0.2
            assert axes.stopping
            t = time.monotonic()
            with pytest.raises(DriveLostError, match="disable: CAN bus silent"):
                await axes.disable()
            await axes.close()
            assert time.monotonic() - t < 0.5
        finally:
            await axes.close()
            if not sim_stopped:
                sim.stop()

    asyncio.run(asyncio.wait_for(body(), 20))


def test_in_process_a_stall_of_the_host_is_not_taken_for_a_silent_bus(request: pytest.FixtureRequest) -> None:
    """After a stall of this whole process (loop and receive thread) the first tick sees every
    drive quiet, exactly as on a silent bus; but it did not tick meanwhile either, so it must not
    blame the bus. The stall is made exact by moving the driver's clocks back 0.5 s (its last
    tick, every frame time) under its receive lock, with a GIL switch interval long enough that
    no other thread runs before that tick has checked (a real stall leaves a race: the receive
    thread may handle a queued frame first)."""
    spec = BusSpec(interface="virtual", channel=f"vcan-host-stall-{request.node.name}")
    cfg = _axes_config()

    async def body() -> None:
        sim = SimEpos2Set(open_bus(spec), [SimAxisConfig(a.node_id, a.gear_ratio) for a in cfg.axes])
        sim.start()
        axes = Epos2Axes(cfg, open_bus(spec), PERIOD_S)
        try:
            await axes.start()
            await axes.enable()
            err, _ = await _tick_until_error(axes, 0.5)
            assert err is None, err
            switch = sys.getswitchinterval()
            sys.setswitchinterval(5.0)
            try:
                stall = 0.5
                with axes._rx_lock:
                    rx = axes._rx
                    rx.last_frame_t -= stall
                    rx.heartbeat_t = [t - stall for t in rx.heartbeat_t]
                sup = axes._supervisor
                sup.check_t -= stall
                sup.tpdo_t = [t - stall for t in sup.tpdo_t]
                with pytest.raises(DriveLostError) as info:
                    axes.tick([0.0] * 4)
            finally:
                sys.setswitchinterval(switch)
            assert "CAN bus silent" not in str(info.value), info.value
            assert info.value.axis is not None  # one drive named, as before this classification
        finally:
            await axes.close()
            sim.stop()

    asyncio.run(asyncio.wait_for(body(), 20))


def test_hub_mute_and_unmute_are_acknowledged(rig: Rig) -> None:
    """The hub's fault-injection control itself (the test above relies on it)."""
    assert rig.hub_command("mute") == "muted"
    assert rig.hub_command("unmute") == "unmuted"
    assert rig.hub_command("bogus").startswith("unknown command")
