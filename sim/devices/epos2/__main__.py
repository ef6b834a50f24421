"""Simulated EPOS2 drives as a process: ``python -m sim.devices.epos2`` (cross-process tests).

Run standalone (e.g. behind :mod:`sim.devices.socketcand_hub`)::

    python -m sim.devices.epos2 --interface socketcand --port 29536 --nodes 1 2 3 4

``--sign`` / ``--zero-offset`` mount the robot (or the first-order plant) on the motors
(:class:`~sim.devices.plant.MountedPlant`); ``--home-switch NODE:QC[:WIDTH]`` puts a home switch
on a motor (raw quadcounts), ``--index-qc`` places the index pulses.

``--report FILE`` writes :meth:`SimEpos2Set.report` (CiA 402 state, EMCY codes, demand,
heartbeat-fault latency per drive, the first bus error) as JSON every ``--report-period-s``; a stdin line
``fault NODE CODE`` injects an EMCY (e.g. ``fault 2 0x7500``), ``freeze NODE`` stops that drive's
TPDOs, ``silence NODE`` its TPDOs and heartbeat, ``power-off NODE`` / ``power-on NODE`` cut and
restore its supply (a power cycle). The process ends when stdin closes.
"""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence

from drivers.bus import BusSpec, open_bus
from sim.devices.epos2.device import SimAxisConfig
from sim.devices.epos2.drive_set import SimEpos2Set
from sim.devices.epos2.homing import HomeReference
from sim.devices.plant import FirstOrderVelocityPlant, MountedPlant, PlantCallback


def main(argv: Sequence[str] | None = None) -> int:
    """Run simulated drives on a bus until stdin closes (for cross-process tests)."""
    p = argparse.ArgumentParser(description="Simulated maxon EPOS2 drives on a python-can bus")
    p.add_argument("--interface", default="socketcand", choices=["socketcand", "virtual", "socketcan"])
    p.add_argument("--channel", default="can0")
    p.add_argument("--port", type=int, default=29536)
    p.add_argument("--nodes", type=int, nargs="+", default=[1])
    p.add_argument("--gear", type=float, default=1.0)
    p.add_argument("--encoder-lines", type=int, default=500)
    p.add_argument("--model", default="70/10", help="EPOS2 model of every drive (drivers/epos2/models.toml)")
    p.add_argument(
        "--robot",
        choices=["one-joint", "rr-planar", "tetis"],
        help="move a simulated robot (sim.plants.velocity_robot) instead of the first-order plant",
    )
    p.add_argument("--q0", type=float, nargs="+", help="robot start configuration [rad] (default zeros)")
    p.add_argument("--payload-kg", type=float, default=0.0, help="unmodelled end-effector payload")
    p.add_argument("--kt", type=float, nargs="+", help="motor torque constants [N m/A] (robot plant)")
    p.add_argument(
        "--sign",
        type=float,
        nargs="+",
        help=(
            "mounting: the joint turns sign × the motor, one +1/-1 per node "
            "(default +1; sim.devices.plant.MountedPlant)"
        ),
    )
    p.add_argument(
        "--zero-offset",
        type=float,
        nargs="+",
        help=("mounting: the joint angle where the motor angle the drive reports is 0, one per node [rad] (default 0)"),
    )
    p.add_argument(
        "--home-switch",
        action="append",
        default=[],
        metavar="NODE:QC[:WIDTH]",
        help=("a home switch on that node's motor from raw position QC over WIDTH qc (default 2000); repeatable"),
    )
    p.add_argument("--index-qc", type=float, default=0.0, help="index pulses at this + k × 4 × lines [raw qc]")
    p.add_argument("--report", help="write SimEpos2Set.report() as JSON to this file every --report-period-s")
    p.add_argument("--report-period-s", type=float, default=0.02)
    a = p.parse_args(argv)
    bus = open_bus(BusSpec(interface=a.interface, channel=a.channel, port=a.port))
    switches: dict[int, tuple[float, float]] = {}
    for text in a.home_switch:
        parts = text.split(":")
        switches[int(parts[0])] = (float(parts[1]), float(parts[2]) if len(parts) > 2 else 2000.0)
    axes = [
        SimAxisConfig(
            n,
            a.gear,
            a.encoder_lines,
            model=a.model,
            home=HomeReference(
                switch_qc=switches.get(n, (None, 0.0))[0],
                switch_width_qc=switches.get(n, (0.0, 2000.0))[1] or 2000.0,
                index_qc=a.index_qc,
            ),
        )
        for n in a.nodes
    ]
    plant: PlantCallback | None = None
    if a.robot:
        from controller.robot import builtin
        from sim.plants.velocity_robot import VelocityDrivenRobot

        robot = builtin(a.robot)
        if a.payload_kg:
            robot = robot.with_payload(a.payload_kg, (0.0, 0.0, 0.0))
        kt = a.kt or [0.0242, 0.0242, 0.0187, 0.0187][: robot.nq]
        plant = VelocityDrivenRobot(robot, [a.gear] * robot.nq, kt, 0.01, a.q0 or [0.0] * robot.nq)
    if a.sign or a.zero_offset:
        sign = a.sign or [1.0] * len(axes)
        offset = a.zero_offset or [0.0] * len(axes)
        plant = MountedPlant(plant or FirstOrderVelocityPlant([a.gear] * len(axes)), sign, offset)
    with SimEpos2Set(bus, axes, plant=plant) as drives:
        done = threading.Event()
        reporter = None
        if a.report:
            reporter = threading.Thread(
                target=_report_loop, args=(drives, a.report, a.report_period_s, done), daemon=True
            )
            reporter.start()
        sys.stdout.write("ready\n")
        sys.stdout.flush()
        # until the parent closes our stdin; a line "fault NODE CODE [REGISTER]" injects an EMCY
        for line in sys.stdin:
            words = line.split()
            if len(words) >= 3 and words[0] == "fault":
                reg = int(words[3], 0) if len(words) > 3 else 0x01
                drives.inject_fault(int(words[1], 0), int(words[2], 0), reg)
                sys.stdout.write(f"fault {words[1]} {words[2]} injected\n")
                sys.stdout.flush()
            elif len(words) == 2 and words[0] in ("power-off", "power-on"):
                node = int(words[1], 0)
                (drives.power_off if words[0] == "power-off" else drives.power_on)(node)
                sys.stdout.write(f"{words[0]} {words[1]} done\n")
                sys.stdout.flush()
            elif len(words) == 2 and words[0] in ("freeze", "silence"):
                drives.freeze_feedback(int(words[1], 0), heartbeat_too=words[0] == "silence")
                sys.stdout.write(f"{words[0]} {words[1]} injected\n")
                sys.stdout.flush()
        done.set()
        if reporter is not None:
            reporter.join(1.0)
    return 0


def _report_loop(drives: SimEpos2Set, path: str, period_s: float, done: threading.Event) -> None:
    """Writes ``drives.report()`` to ``path`` atomically every ``period_s`` until ``done``."""
    import json
    import os

    tmp = f"{path}.tmp"
    while not done.wait(period_s):
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(drives.report(), f)
        os.replace(tmp, path)


if __name__ == "__main__":
    raise SystemExit(main())
