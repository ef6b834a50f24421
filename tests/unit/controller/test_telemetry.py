"""Telemetry over real Zenoh sessions on 127.0.0.1: samples, the config queryable, the bounded
buffer, and security settings passed through the config (TLS with generated certificates,
user/password)."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh

from controller.streams import FIELDS, RECORDS, JointsSample, PlannerSample, StatusSample, payload
from controller.telemetry import (
    PendingQuery,
    Telemetry,
    TelemetryError,
    ZenohSettings,
    query_config,
    session_config,
    subscribe,
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(pred: Any, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


def collect(settings: ZenohSettings, prefix: str) -> tuple[Any, Any, list[tuple[str, dict[str, Any]]]]:
    got: list[tuple[str, dict[str, Any]]] = []
    session, sub = subscribe(settings, prefix, lambda stream, payload: got.append((stream, payload)))
    return session, sub, got


def test_samples_arrive_and_the_config_is_served() -> None:
    port = free_port()
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)), "ebplan/t1", json.dumps({"robot": "x"}))
    tele.start()
    client = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",))
    session, sub, got = collect(client, "ebplan/t1")
    try:
        assert wait_for(lambda: query_config(session, "ebplan/t1", timeout_s=0.3) is not None)
        assert query_config(session, "ebplan/t1") == {"robot": "x"}
        for k in range(20):
            tele.offer(PlannerSample(k * 0.02, 0.1, 0.2, 0.0, 42.0, -1.0, 100.0, 101.0, 12.0, 900, 1))
            two = [0.0, 1.0]
            tele.offer(JointsSample(k * 0.02, two, two, two, two, two, two, two))
        tele.offer(StatusSample(0.4, "running", [], 0, 0, 20, ""))
        assert wait_for(lambda: sum(s == "planner" for s, _ in got) == 20)
        planner = [p for s, p in got if s == "planner"]
        assert planner[0]["v"] == 42.0
        assert set(planner[0]) == {
            "t",
            "s",
            "sd",
            "sdd",
            "v",
            "error",
            "budget",
            "predicted_energy",
            "step_us",
            "horizon",
            "status",
        }
        assert wait_for(lambda: any(s == "status" for s, _ in got))
        status = next(p for s, p in got if s == "status")
        assert set(status) == {"t", "state", "faults", "overruns", "dropped", "ticks", "message"}  # no daemon fields
        joints = next(p for s, p in got if s == "joints")
        assert set(joints) == set(FIELDS[1])
    finally:
        sub.undeclare()
        session.close()
        tele.stop()


def test_every_stream_record_is_its_payload_schema() -> None:
    """The records the senders build and the schemas the subscribers read name the same fields:
    a field added to one and not the other fails here, not in a subscriber."""
    from controller.streams import SCHEMAS
    from controller.views.schemas import EBPLAN

    for record, schema_name in zip(RECORDS, SCHEMAS, strict=True):
        schema = EBPLAN[schema_name]
        run_file_only = {k for k, v in schema["properties"].items() if "run files only" in v["description"]}
        assert set(record._fields) == set(schema["properties"]) - run_file_only, schema_name
        assert set(schema["required"]) <= set(record._fields)
        optional = set(record._field_defaults)
        assert set(schema["required"]).isdisjoint(optional)
    daemon = StatusSample(1.0, "ready", [], 0, 0, 5, "", previous="enabling", seq=3, run_id=None, lease="op", mono=9.0)
    assert "run_id" not in payload(daemon)  # a None default is left out
    assert payload(daemon)["previous"] == "enabling"
    with pytest.raises(TypeError):
        JointsSample(0.0, [], [], [], [])  # type: ignore[call-arg]  # the hold's old five fields


def test_a_full_buffer_drops_and_counts_without_blocking() -> None:
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{free_port()}",)), "ebplan/t2", "{}", capacity=8)
    # not started: nothing drains the buffer
    t0 = time.perf_counter()
    sample = PlannerSample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0)
    results = [tele.offer(sample) for _ in range(1000)]
    elapsed = time.perf_counter() - t0
    assert results.count(True) == 8
    assert tele.dropped == 992
    assert elapsed < 0.5


def test_subscribe_json_is_latest_value_only_and_drained_at_a_low_rate() -> None:
    """A burst on the subscribed key: the consumer sees a few samples (at most one per poll), the
    newest one last, from the subscription thread; bad payloads arrive as ``{}``."""
    port = free_port()
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)), "ebplan/t3", "{}", poll_s=0.02)
    tele.start()
    got: list[tuple[str, dict[str, Any]]] = []
    tele.subscribe_json("ebplan/t3/battery", lambda v: got.append((threading.current_thread().name, v)))
    peer = zenoh.open(session_config(ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",))))
    try:

        def connected() -> bool:  # the peer's first puts may precede the link
            peer.put("ebplan/t3/battery", '{"joules": -1}')
            time.sleep(0.05)
            return bool(got)

        assert wait_for(connected)
        got.clear()
        t0 = time.monotonic()
        n = 20000
        for i in range(n):
            peer.put("ebplan/t3/battery", json.dumps({"joules": float(i)}))
        peer.put("ebplan/t3/battery", '{"joules": 1e9}', congestion_control=zenoh.CongestionControl.BLOCK)
        assert wait_for(lambda: bool(got) and got[-1][1] == {"joules": 1e9})
        elapsed = time.monotonic() - t0
        assert {name for name, _ in got} == {"ebplan-subscriptions"}
        # at most one sample per poll (+1 for a poll already running), never all of them
        assert len(got) <= elapsed / 0.02 + 2, (len(got), elapsed)
        values = [v["joules"] for _, v in got]
        assert values == sorted(values)  # never an older sample after a newer one
        for bad in ("[1, 2]", "not json", b"\xff\xfe"):
            got.clear()
            peer.put("ebplan/t3/battery", bad)
            assert wait_for(lambda: bool(got))
            assert got[-1][1] == {}
    finally:
        peer.close()  # type: ignore[no-untyped-call]  # zenoh's Session.close is unannotated
        tele.stop()
    assert tele.received >= 5


def test_default_session_listens_on_loopback_only() -> None:
    settings = ZenohSettings()
    assert settings.listen == ("tcp/127.0.0.1:7447",)
    assert all("127.0.0.1" in e for e in settings.listen)


def test_bad_zenoh_fragment_is_a_clear_error() -> None:
    with pytest.raises(TelemetryError, match="telemetry"):
        Telemetry(ZenohSettings(listen=("tcp/127.0.0.1:1",), extra={"mode": "bogus"}), "ebplan/x", "{}").start()


def make_ca_and_cert(d: Path, name: str) -> tuple[Path, Path, Path]:
    """A CA and a server certificate for 127.0.0.1 / localhost (openssl, EC P-256)."""
    ca_key, ca = d / f"{name}-ca.key", d / f"{name}-ca.pem"
    key, csr, crt, ext = d / f"{name}.key", d / f"{name}.csr", d / f"{name}.pem", d / f"{name}.ext"

    def run(*a: str) -> subprocess.CompletedProcess[bytes]:
        return subprocess.run(["openssl", *a], check=True, capture_output=True)

    run("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(ca_key))
    run("req", "-x509", "-new", "-key", str(ca_key), "-subj", f"/CN={name}-ca", "-days", "2", "-out", str(ca))
    run("ecparam", "-name", "prime256v1", "-genkey", "-noout", "-out", str(key))
    run("req", "-new", "-key", str(key), "-subj", "/CN=localhost", "-out", str(csr))
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    run(
        "x509",
        "-req",
        "-in",
        str(csr),
        "-CA",
        str(ca),
        "-CAkey",
        str(ca_key),
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        str(ext),
        "-out",
        str(crt),
    )
    return ca, crt, key


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_tls_settings_pass_through_and_a_foreign_ca_is_refused(tmp_path: Path) -> None:
    ca, crt, key = make_ca_and_cert(tmp_path, "ebplan")
    other_ca, _, _ = make_ca_and_cert(tmp_path, "other")
    port = free_port()
    server_tls = {"transport": {"link": {"tls": {"listen_certificate": str(crt), "listen_private_key": str(key)}}}}
    tele = Telemetry(ZenohSettings(listen=(f"tls/localhost:{port}",), extra=server_tls), "ebplan/tls", '{"ok": 1}')
    tele.start()

    def client(root: Path) -> ZenohSettings:
        return ZenohSettings(
            listen=(),
            connect=(f"tls/localhost:{port}",),
            extra={"transport": {"link": {"tls": {"root_ca_certificate": str(root)}}}},
        )

    good, good_sub, got = collect(client(ca), "ebplan/tls")
    bad, bad_sub, got_bad = collect(client(other_ca), "ebplan/tls")
    plain, plain_sub, got_plain = collect(ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",)), "ebplan/tls")
    try:
        assert wait_for(lambda: query_config(good, "ebplan/tls", timeout_s=0.3) is not None)
        for _ in range(5):
            tele.offer(StatusSample(0.0, "running", [], 0, 0, 0, ""))
        assert wait_for(lambda: len(got) >= 5)
        time.sleep(0.3)
        assert got_bad == []  # the certificate does not chain to the CA this client trusts
        assert got_plain == []  # and plain TCP does not speak TLS
    finally:
        for sub, sess in ((good_sub, good), (bad_sub, bad), (plain_sub, plain)):
            sub.undeclare()
            sess.close()
        tele.stop()


def test_user_password_settings_pass_through(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("ebplan:s3cret\n")
    port = free_port()
    auth = {"transport": {"auth": {"usrpwd": {"user": "ebplan", "password": "s3cret", "dictionary_file": str(users)}}}}
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",), extra=auth), "ebplan/pw", '{"ok": 1}')
    tele.start()

    def client(password: str) -> ZenohSettings:
        return ZenohSettings(
            listen=(),
            connect=(f"tcp/127.0.0.1:{port}",),
            extra={"transport": {"auth": {"usrpwd": {"user": "ebplan", "password": password}}}},
        )

    good, good_sub, got = collect(client("s3cret"), "ebplan/pw")
    bad, bad_sub, got_bad = collect(client("wrong"), "ebplan/pw")
    try:
        assert wait_for(lambda: query_config(good, "ebplan/pw", timeout_s=0.3) is not None)
        for _ in range(5):
            tele.offer(StatusSample(0.0, "running", [], 0, 0, 0, ""))
        assert wait_for(lambda: len(got) >= 5)
        time.sleep(0.3)
        assert got_bad == []
    finally:
        for sub, sess in ((good_sub, good), (bad_sub, bad)):
            sub.undeclare()
            sess.close()
        tele.stop()


def test_zenoh_is_imported_only_by_the_telemetry_module() -> None:
    root = Path(__file__).resolve().parents[3]
    offenders = [
        str(p.relative_to(root))
        for pkg in ("controller", "drivers", "sim", "fmu")
        for p in (root / pkg).rglob("*.py")
        if p.name != "telemetry.py" and ("import zenoh" in p.read_text() or "from zenoh" in p.read_text())
    ]
    assert offenders == []


def test_a_queryable_answers_its_exact_key_only_and_a_wildcard_put_is_no_reading() -> None:
    """Zenoh hands a queryable every query whose key expression intersects its key, and a
    subscriber every put on an intersecting key: ``serve`` and ``subscribe_json`` take the exact
    key only (the daemon authorises commands and the battery reading by key, issue 22)."""
    port = free_port()
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)), "ebplan/t5", "{}", poll_s=0.02)
    tele.start()
    seen: list[str] = []
    readings: list[dict[str, Any]] = []

    def on_query(key: str, payload: str, pending: PendingQuery) -> None:
        seen.append(key)
        pending.reply("{}")

    tele.serve("ebplan/t5/cmd/lease", on_query)
    tele.subscribe_json("ebplan/t5/battery", readings.append)
    with pytest.raises(TelemetryError, match="one concrete key"):
        tele.serve("ebplan/t5/cmd/*", lambda key, payload, pending: None)
    peer = zenoh.open(session_config(ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",))))
    try:

        def answered(key: str) -> int:
            return sum(1 for r in peer.get(key, timeout=1.0) if r.ok is not None)

        assert wait_for(lambda: answered("ebplan/t5/cmd/lease") == 1)
        wild = ["**", "**/lease", "ebplan/t5/*/lease", "ebplan/*/cmd/lease", "ebplan/t5/cmd/*", "ebplan/t5/cmd/l$*"]
        seen.clear()
        assert [answered(k) for k in wild] == [0] * len(wild)
        assert seen == []
        assert tele.wildcard_queries == len(wild) + 1  # ``**`` reached the config queryable too
        assert answered("ebplan/t5/config") == 1
        assert answered("ebplan/t5/*") == 0  # the config queryable too
        for key in ("ebplan/t5/*", "**/battery", "ebplan/*/battery"):
            peer.put(key, '{"joules": 5}')
        time.sleep(0.1)
        peer.put("ebplan/t5/battery", '{"joules": 7}')
        assert wait_for(lambda: readings == [{"joules": 7}])
        time.sleep(0.1)
        assert readings == [{"joules": 7}]
    finally:
        peer.close()  # type: ignore[no-untyped-call]
        tele.stop()


def test_the_ros2_encoding_runs_in_the_publisher_thread_never_in_offer() -> None:
    """offer() (the control tick's side) only queues; the ROS 2 source encodes in the telemetry
    thread, and its topics and tokens are declared on the session."""
    from controller.config import load_service_config
    from controller.ros2.node import ros2_node

    node = ros2_node(load_service_config(None, ["telemetry.ros2.enabled=true"]))
    assert node is not None
    threads: list[str] = []
    encode = node.encode

    def spy(stream: str, fields: Any, ns: int) -> Any:
        threads.append(threading.current_thread().name)
        return encode(stream, fields, ns)

    node.encode = spy  # type: ignore[method-assign]
    port = free_port()
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)), "ebplan/r2", "{}", ros2=node)
    tele.start()
    client = zenoh.open(session_config(ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",))))
    got: list[str] = []
    sub = client.declare_subscriber("0/**", lambda s: got.append(str(s.key_expr)))
    try:
        assert wait_for(lambda: len(list(client.liveliness().get("@ros2_lv/0/**", timeout=0.3))) == 5)
        for k in range(10):
            zero = [0.0] * 4
            tele.offer(JointsSample(k * 0.02, zero, zero, [0.1] * 4, zero, zero, zero, zero))
        assert wait_for(lambda: sum(k.startswith("0/joint_states/") for k in got) == 10)
        assert set(threads) == {"ebplan-telemetry"}  # never the caller of offer() (MainThread)
        assert sum(k.startswith("0/tf/") for k in got) == 10
        assert tele.dropped == 0
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]
        client.close()  # type: ignore[no-untyped-call]
        tele.stop()


def test_the_liveliness_token_comes_last_when_asked_so_a_client_that_saw_it_is_answered() -> None:
    """The daemon serves its commands, then announces ``<prefix>/alive``: ``ebplan ctl`` (and the
    tests) wait for the token and then query; a token before the queryables gave an empty reply."""
    port = free_port()
    tele = Telemetry(ZenohSettings(listen=(f"tcp/127.0.0.1:{port}",)), "ebplan/live", "{}")
    tele.start(announce=False)
    client = zenoh.open(session_config(ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",))))

    def alive() -> bool:
        return any(r.ok is not None for r in client.liveliness().get("ebplan/live/alive", timeout=0.3))

    try:
        assert wait_for(lambda: query_config(client, "ebplan/live", timeout_s=0.3) is not None)  # linked
        assert not alive()
        tele.announce()
        assert wait_for(alive)
    finally:
        client.close()  # type: ignore[no-untyped-call]
        tele.stop()
