"""ROS 2 tools see the robot: the daemon (``telemetry.ros2.enabled``, embedded simulated drives, the
login and access control on) watched by a raw Zenoh peer logged in as a viewer, everything it
receives checked with rosbags' Jazzy type store, not with the project's own encoder: every data
key's type name and RIHS01 hash, every payload decoded, the 33-byte attachments with increasing
sequence numbers, the node's and publishers' liveliness tokens (what ``ros2 topic list`` reads),
and ``/robot_description`` got late from the publisher's cache (transient local)."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
import zenoh.ext

from controller.ros2.graph import parse_attachment
from controller.telemetry import ZenohSettings, session_config
from tests.support.daemon import Source, embedded_daemon, login
from tests.support.processes import stop
from tests.unit.ros2.test_ros2_messages import jazzy

pytestmark = pytest.mark.integration
DOMAIN = 7
TOPICS = {
    "joint_states": "sensor_msgs::msg::dds_::JointState_",
    "tf": "tf2_msgs::msg::dds_::TFMessage_",
    "robot_description": "std_msgs::msg::dds_::String_",
    "ebplan/controller_state": "control_msgs::msg::dds_::JointTrajectoryControllerState_",
}
TYPES = {
    "sensor_msgs::msg::dds_::JointState_": "sensor_msgs/msg/JointState",
    "tf2_msgs::msg::dds_::TFMessage_": "tf2_msgs/msg/TFMessage",
    "std_msgs::msg::dds_::String_": "std_msgs/msg/String",
    "control_msgs::msg::dds_::JointTrajectoryControllerState_": "control_msgs/msg/JointTrajectoryControllerState",
}


class RawPeer:
    """A Zenoh peer that is no ROS node and no ebplan tool: it logs in and subscribes to the domain."""

    def __init__(self, port: int, user: str = "viewer") -> None:
        settings = ZenohSettings(listen=(), connect=(f"tcp/127.0.0.1:{port}",), extra=login(user))
        self.session = zenoh.open(session_config(settings))
        self.samples: list[tuple[str, bytes, bytes | None, int]] = []
        self._lock = threading.Lock()
        self.sub = self.session.declare_subscriber(f"{DOMAIN}/**", self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        att = sample.attachment
        with self._lock:
            self.samples.append(
                (
                    str(sample.key_expr),
                    bytes(sample.payload.to_bytes()),
                    None if att is None else bytes(att.to_bytes()),
                    time.time_ns(),
                )
            )

    def by_key(self) -> dict[str, list[tuple[bytes, bytes | None, int]]]:
        out: dict[str, list[tuple[bytes, bytes | None, int]]] = {}
        with self._lock:
            for key, payload, att, ns in self.samples:
                out.setdefault(key, []).append((payload, att, ns))
        return out

    def tokens(self) -> list[str]:
        replies = self.session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=2.0)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

    def late_robot_description(self, key: str) -> list[tuple[str, bytes, bytes | None, int]]:
        """What a transient-local subscriber that arrives now gets (the publisher's cache)."""
        got: list[tuple[str, bytes, bytes | None, int]] = []

        def on(s: zenoh.Sample) -> None:
            att = None if s.attachment is None else bytes(s.attachment.to_bytes())
            got.append((str(s.key_expr), bytes(s.payload.to_bytes()), att, time.time_ns()))

        subscribed_ns = time.time_ns()
        sub = zenoh.ext.declare_advanced_subscriber(
            self.session, key, on, history=zenoh.ext.HistoryConfig(detect_late_publishers=True)
        )
        time.sleep(1.0)
        sub.undeclare()  # type: ignore[no-untyped-call]
        # only what was put before this subscriber existed: the publisher's cache, not a live sample
        return [g for g in got if g[2] is not None and parse_attachment(g[2])[1] < subscribed_ns]

    def close(self) -> None:
        self.sub.undeclare()  # type: ignore[no-untyped-call]
        self.session.close()  # type: ignore[no-untyped-call]


def test_a_raw_zenoh_peer_decodes_every_ros2_topic_of_the_daemon_with_rosbags(tmp_path: Path) -> None:
    store = jazzy()
    proc, zport = embedded_daemon(
        tmp_path, "--set", "telemetry.ros2.enabled=true", "--set", f"telemetry.ros2.domain_id={DOMAIN}"
    )
    op = Source(zport, name="ros2-operator")
    peer = None
    try:
        assert op.wait(40), "no daemon"
        op.wait_state("idle", 30)
        peer = RawPeer(zport)
        op.acquire()
        op.ok("enable")
        op.ok("goto-start", path="short")
        op.wait_state("ready", 30)
        op.ok("run", path="short")  # accepted once the run has the axes
        run_ns = time.time_ns()  # the states before it are the hold's and the goto-start's
        op.wait_state("running", 5)
        op.wait_state("ready", 60)
        tokens = peer.tokens()
        by_key = peer.by_key()
        # the URDF was put when the daemon started, before this peer subscribed: a transient-local
        # subscriber gets it from the publisher's cache (a plain one at the next re-publication)
        late = peer.late_robot_description(f"{DOMAIN}/robot_description/{TOPICS['robot_description']}/*")
        op.ok("disable")
    finally:
        if peer is not None:
            peer.close()
        op.close()
        stop(proc)

    assert late, "no /robot_description from the publisher's cache"
    for key, payload, att, ns in late[:1]:
        by_key.setdefault(key, []).insert(0, (payload, att, ns))
    # one data key per topic: <domain>/<topic>/<DDS type>/<RIHS01 hash>, the hash rosbags computes
    assert len(by_key) == 4, sorted(by_key)
    decoded: dict[str, list[Any]] = {}
    for key, samples in by_key.items():
        domain, rest = key.split("/", 1)
        topic, dds_type, type_hash = rest.rsplit("/", 2)
        assert domain == str(DOMAIN)
        assert TOPICS[topic] == dds_type, key
        typename = TYPES[dds_type]
        assert type_hash == store.hash_rihs01(typename), key
        sequences, gids = [], set()
        for payload, att, received_ns in samples:
            assert att is not None, f"{topic}: no attachment"
            assert len(att) == 33, f"{topic}: attachment {att!r}"
            seq, source_ns, gid = parse_attachment(att)
            sequences.append(seq)
            gids.add(gid)
            # the source timestamp is the publisher's clock when it put the sample (the cached URDF:
            # at the daemon's start)
            assert 0 <= received_ns - source_ns < (120e9 if topic == "robot_description" else 5e9)
            decoded.setdefault(topic, []).append(store.deserialize_cdr(payload, typename))
        if topic == "robot_description":  # the cached sample (maybe also received live), re-publications
            sequences = sorted(set(sequences))
        assert sequences == list(range(sequences[0], sequences[0] + len(sequences))), topic  # increasing, no gap
        assert len(gids) == 1, topic  # one publisher
    joint_states = decoded["joint_states"]
    assert len(joint_states) > 100
    assert all(list(m.name) == ["joint1", "joint2", "joint3", "joint4"] for m in joint_states)
    assert all(len(m.effort) == 4 for m in joint_states)  # the simulation knows k_t: joint torque
    frames = [(t.header.frame_id, t.child_frame_id) for t in decoded["tf"][-1].transforms]
    assert frames[0] == ("world", "base_link")
    assert ("frame4", "ee") in frames
    assert len(frames) == 10  # world, base_link, link1..4, frame1..4, ee: the whole chain
    states = decoded["ebplan/controller_state"]
    assert len(states) > 20  # while the path ran
    assert all(list(m.joint_names) == ["joint1", "joint2", "joint3", "joint4"] for m in states)
    # the daemon's own moves publish a reference too (goto-start, hold): no prediction there, NaN
    run_states = [m for m in states if m.header.stamp.sec * 10**9 + m.header.stamp.nanosec >= run_ns]
    assert all(math.isnan(m.speed_scaling_factor) for m in states[: len(states) - len(run_states)])
    factors = [m.speed_scaling_factor for m in run_states]
    first = next(k for k, f in enumerate(factors) if math.isfinite(f))
    assert first <= 15  # NaN only until the run's first re-plan (planner.predict_every = 10 ticks)
    assert all(math.isfinite(f) and 0.5 < f < 2.0 for f in factors[first:]), factors
    for m in states:
        assert m.error.positions == pytest.approx(m.reference.positions - m.feedback.positions)
    description = decoded["robot_description"][0].data
    assert description.startswith("<?xml")
    assert '<robot name="tetis">' in description

    # the graph: the node's NN token and one MP token per publisher, matching the data keys
    node_tokens = [t for t in tokens if t.split("/")[5] == "NN"]
    assert len(node_tokens) == 1, tokens
    assert node_tokens[0].endswith("/NN/%/%/ebplan")
    publishers = [t.split("/") for t in tokens if t.split("/")[5] == "MP"]
    assert len(publishers) == 4, tokens
    seen = {}
    for parts in publishers:
        assert parts[:2] == ["@ros2_lv", str(DOMAIN)]
        topic, dds_type, type_hash, qos = parts[9:13]
        seen[topic] = (dds_type, type_hash, qos)
    assert seen["%joint_states"][0] == TOPICS["joint_states"]
    assert seen["%robot_description"][2] == ":1:,1:,:,:,,"  # transient local, depth 1
    assert seen["%ebplan%controller_state"][1] == store.hash_rihs01(TYPES[TOPICS["ebplan/controller_state"]])
    print(json.dumps({k: len(v) for k, v in by_key.items()}))  # noqa: T201 - the counts (-s)


@pytest.mark.parametrize("command", ["run", "serve"])
def test_a_robot_with_an_unnamed_joint_is_refused_at_start_naming_the_key(tmp_path: Path, command: str) -> None:
    """The joints are named in /joint_states, /tf and the trace labels: a URDF joint without a
    name is a configuration error (exit 2, one line naming robot.urdf), before anything starts."""
    import subprocess
    import sys

    from controller.robot.builtin import builtin_spec
    from controller.robot.urdf_export import dh_to_urdf
    from tests.support.processes import ROOT, free_port

    urdf = tmp_path / "tetis-noname.urdf"
    urdf.write_text(dh_to_urdf(builtin_spec("tetis")).replace('name="joint3"', 'name=""'))
    args = [sys.executable, "-m", "controller.cli", command, "--set", f'robot.urdf="{urdf}"']
    args += ["--set", f'telemetry.listen=["tcp/127.0.0.1:{free_port()}"]', "--set", "telemetry.ros2.enabled=true"]
    if command == "serve":
        args += ["--set", 'commands.auth="none"', "--out", str(tmp_path / "runs")]
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "robot.urdf: joint 3 has no name" in proc.stderr.strip().splitlines()[-1]
    assert "Traceback" not in proc.stderr
