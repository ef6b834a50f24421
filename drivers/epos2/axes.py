"""Async driver for N maxon EPOS2 drives over CANopen in Profile Velocity Mode.

It composes the start-up plan (:mod:`~drivers.epos2.setup`), the SDO clients
(:mod:`~drivers.epos2.sdo`), the receive side (:mod:`~drivers.epos2.rx`), the fault
classification (:mod:`~drivers.epos2.supervision`), the CiA 402 sequences
(:mod:`~drivers.epos2.sequences`) and the watch for another master (:mod:`~drivers.epos2.watch`)
around one canopen ``Network``. Facts and pitfalls behind every
choice here are in ``docs/epos2-canopen.md``.

Usage from an asyncio control loop::

    config = Epos2Config(interface="socketcan", channel="can0",
                         axes=(AxisConfig(node_id=1, gear_ratio=100.0), ...))
    axes = Epos2Axes(config, open_bus(config), sync_period_s=0.02)
    await axes.start()            # listen, NMT reset, boot-up, SDO configuration in PRE-OP, NMT start
    await axes.enable()           # CiA 402: shutdown → switch on → enable operation
    while running:                # every sync_period_s
        fb = axes.tick(qd_cmd)    # never blocks; raises DriveError on a fault (after stopping)
        ...                       # fb.q_rad, fb.qd_rad_s, fb.current_a, fb.energy_a_rad
    await axes.disable()          # ramp to 0, shutdown, disable voltage, disarm 0x1016
    await axes.close()

Startup methods are coroutines; their blocking SDO transfers run in a worker thread
(:func:`asyncio.to_thread`), serialized by one lock per node (canopen's ``SdoClient`` is not
thread-safe). :meth:`Epos2Axes.tick` is plain and non-blocking:

1. send SYNC (the drives answer with TxPDO1/TxPDO2, type 1),
2. send the host heartbeat (0x700 + host id, data 0x05) — from the control loop itself, so a
   stalled loop stops the drives through their consumer heartbeat (0x1016),
3. copy the latest TPDO snapshot into preallocated arrays (these values answer the *previous*
   SYNC: feedback is one period old),
4. check for faults (EMCY, statusword fault bit, lost drive heartbeat, unexpected state),
5. send RxPDO1 per axis: controlword 0x000F and the target velocity, converted from rad/s at
   the joint to rpm at the motor (sign and gear ratio, :mod:`~drivers.epos2.joints`) and clamped
   to 0x607F.

On a fault, the tick commands every axis to quick stop (controlword 0x0002, velocity 0) and
raises :class:`~drivers.errors.DriveFaultError` (or :class:`~drivers.errors.DriveLostError`)
naming the axis and the EMCY code; later ticks keep the axes stopped and ignore the commanded
velocities until :meth:`Epos2Axes.reset` and :meth:`Epos2Axes.enable`.

What the drives are is this object's to tell (:mod:`drivers.status`), never the caller's to
decode: :attr:`Epos2Axes.boot_faults` (drives found in FAULT at start), :meth:`Epos2Axes.statuses`
(as last heard) and :meth:`Epos2Axes.read_statuses` (read by SDO), :meth:`Epos2Axes.reset`
(configure again, fault reset, disable, read back: a drive still in FAULT is named with its
EMCY), and :meth:`Epos2Axes.watch` for an idle caller (EMCY, heartbeat lost or back, a drive
that booted again, another master). A drive that lost its configuration — a power cycle brings
it back in PRE-OPERATIONAL with no PDO mapping and no heartbeat — is configured again by the
next :meth:`Epos2Axes.enable` or :meth:`Epos2Axes.reset`.

One master per bus: :meth:`Epos2Axes.start` listens ``master_listen_s`` before it sends
anything, :meth:`Epos2Axes.enable` looks at the ``master_listen_s`` just past, and either refuses
with :class:`~drivers.errors.OtherMasterError` (COB-IDs, counts, times) when frames only a master
sends came from elsewhere. While the drives are disabled the host beats from a thread
(:class:`~drivers.epos2.watch.HostBeat`), so that another host starting on the bus hears this
idle one.

The bus itself can go: a frame that cannot be sent (socket closed or reset, python-can's receive
thread stopped by an error) raises :class:`~drivers.errors.BusError` naming the cause and latches
:attr:`Epos2Axes.bus_lost`; a drive about to be declared lost, while the loop kept ticking and
no frame at all came from any drive for half ``drive_heartbeat_timeout_s``, raises
:class:`~drivers.errors.DriveLostError` "CAN bus silent" (the bus, not that drive; a stall of
this process keeps the per-drive messages). Either way nothing more can be commanded or
confirmed: :meth:`Epos2Axes.disable` raises at once instead of waiting out its timeouts,
:meth:`Epos2Axes.close` skips the SDO disarm and only releases the bus, and the drives stop on
their own through the consumer heartbeat (0x1016: host silent → EMCY 0x8130, quick stop, FAULT).

Units at this API: joint position [rad], joint velocity [rad/s], motor current [A] (signed as the
joint), energy estimate of eq. 5.1 [A·rad] (see :mod:`drivers.energy`). Every conversion between
the drives' motor units and joint coordinates — sign, zero offset, gear, encoder — is
:attr:`Epos2Axes.joints` (:class:`~drivers.epos2.joints.JointMap`), the one place that applies
them. Axis numbers are indices into ``config.axes``.

Homing (:meth:`Epos2Axes.home`): the configured axes run the EPOS2's Homing Mode (0x6060 = 6) in
non-control cycles, then go back to Profile Velocity Mode (:mod:`~drivers.epos2.homing`).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Collection, Sequence
from typing import cast

import can
import canopen
import numpy as np

from drivers import od
from drivers.busload import cyclic_bus_load
from drivers.cia402 import Controlword, State, state_from_statusword
from drivers.energy import EnergyEstimator
from drivers.epos2 import sequences
from drivers.epos2.config import Epos2Config, HomingConfig, timing_problem
from drivers.epos2.homing import HomingResult, run_homing
from drivers.epos2.joints import JointMap
from drivers.epos2.rx import F64, Feedback, FrameCounter, Receiver
from drivers.epos2.sdo import SdoPort
from drivers.epos2.setup import homing_plan, startup_plan, velocity_mode_plan
from drivers.epos2.supervision import Snapshot, Supervisor
from drivers.epos2.watch import DriveWatcher, HostBeat, MasterWatch
from drivers.errors import (
    BusError,
    DriveCommandError,
    DriveConfigError,
    DriveError,
    DriveFaultError,
    DriveLostError,
    DriveTimeoutError,
    SdoAbortError,
    cause_text,
)
from drivers.status import DriveStatus, ForeignTraffic, ResetReport, WatchReport

logger = logging.getLogger("drivers.epos2")

_TWO_PI = 2.0 * math.pi
_HEARTBEAT_OPERATIONAL = bytes([od.NMT_STATE_OPERATIONAL])
_FAULTY = (State.FAULT, State.FAULT_REACTION_ACTIVE)
#: what a drive that cannot be read or configured raises (a bus that is gone raises on)
_UNREACHABLE = (DriveTimeoutError, SdoAbortError, DriveConfigError)


class Epos2Axes:
    """N EPOS2 drives on one CAN bus, in Profile Velocity Mode, driven from an asyncio loop.

    :param config: the drive set.
    :param bus: an open python-can bus (see :func:`drivers.bus.open_bus`); this object takes
        ownership and shuts it down in :meth:`close`.
    :param sync_period_s: the control (SYNC) period: one :meth:`tick` per period [s]. Refused
        with :class:`DriveConfigError` when the drive settings cannot take it
        (:func:`~drivers.epos2.config.timing_problem`).
    """

    def __init__(self, config: Epos2Config, bus: can.BusABC, sync_period_s: float) -> None:
        problem = timing_problem(config, sync_period_s)
        if problem is not None:
            raise DriveConfigError(f"drive settings at a SYNC period of {sync_period_s:g} s: {problem}")
        self.config = config
        self.sync_period_s = sync_period_s  #: the control (SYNC) period [s]
        n = len(config.axes)
        self.n_axes = n
        #: bus load of the cyclic traffic, fraction of the bitrate
        self.load = cyclic_bus_load(n, sync_period_s, config.bitrate, config.producer_heartbeat_ms / 1000.0)
        self._network = canopen.Network(bus)
        # Instance overrides of canopen's class-level tunables: a short receive cycle lets the
        # notifier thread end before the bus is shut down (else it raises on a closed bus).
        self._network.NOTIFIER_CYCLE = config.notifier_cycle_s
        self._network.NOTIFIER_SHUTDOWN_TIMEOUT = 4 * config.notifier_cycle_s + 0.1
        node_ids = tuple(a.node_id for a in config.axes)
        self._receiver = Receiver(node_ids)
        self._rx_lock = self._receiver.lock
        self._rx = self._receiver.state
        cast("list[can.Listener]", self._network.listeners).append(FrameCounter(self._rx, self._network.subscribers))
        self._master_watch = MasterWatch(node_ids, config.host_node_id)
        cast("list[can.Listener]", self._network.listeners).append(self._master_watch)
        self._sdo = SdoPort(node_ids)
        self._supervisor = Supervisor(node_ids, config.drive_heartbeat_timeout_s)
        self._watcher = DriveWatcher(node_ids, config.drive_heartbeat_timeout_s, config.master_listen_s)
        #: the host's heartbeat while the drives are disabled (another host hears this one)
        self._host_beat = HostBeat(self._send_host_heartbeat, config.producer_heartbeat_ms / 1000.0)
        self._boot_faults: tuple[DriveStatus, ...] = ()
        self._snap = Snapshot.empty(n)
        self._cycle = sequences.CycleIO(
            config=config,
            sync_and_wait=self._sync_and_wait,
            finish_cycle=self._finish_cycle,
            velocities_rpm=self._receiver.velocities_rpm,
            fault_of=self._fault_of,
            require_bus=self._require_bus,
            require_heard=self._require_heard,
        )
        self.joints = JointMap.of(config.axes)  #: motor ↔ joint coordinates (sign, zero offset, gear)
        self._max_rpm = [a.max_velocity_rpm for a in config.axes]
        self._rpdo_cob = [od.RPDO_BASE[0] + a.node_id for a in config.axes]
        self._rpdo_buf = [bytearray(6) for _ in range(n)]
        self._hb_cob = od.HEARTBEAT_BASE + config.host_node_id
        # Scratch for the snapshot (copied under the lock, converted outside it).
        self._pos = np.zeros(n)
        self._vel = np.zeros(n)
        self._cur = np.zeros(n)
        self.feedback = Feedback.zeros(n)  #: the buffers ``tick`` writes unless given ``out``
        self._energy = EnergyEstimator(n)
        self._stopping = False  # all axes commanded to quick stop until enable()
        self._bus_lost: str | None = None  # why a frame could not be sent (latched for good)
        self._enabled = False
        self._started = False
        self._consumer_armed = False
        self._sync_count = 0

    # ------------------------------------------------------------------ properties
    @property
    def network(self) -> canopen.Network:
        """The canopen network (for tests and diagnostics; do not send from other threads)."""
        return self._network

    @property
    def malformed_frames(self) -> int:
        """Frames on our COB-IDs with a wrong length, ignored."""
        return self._rx.malformed

    @property
    def unknown_frames(self) -> int:
        """Frames with a COB-ID nobody here subscribes to, ignored."""
        return self._rx.unknown

    @property
    def faulted_axes(self) -> tuple[int, ...]:
        """Axes latched as faulted since the last :meth:`fault_reset`."""
        return tuple(k for k, f in enumerate(self._supervisor.faulted) if f)

    @property
    def stopping(self) -> bool:
        """True after a fault: ticks command quick stop and ignore velocities."""
        return self._stopping

    @property
    def bus_lost(self) -> str | None:
        """Why the bus was lost (the first frame that could not be sent), or None."""
        return self._bus_lost

    def states(self) -> tuple[State, ...]:
        """CiA 402 state of every axis from the latest statusword."""
        return tuple(state_from_statusword(sw) for sw in self._receiver.statuswords())

    # ------------------------------------------------------------------ what the drives are
    @property
    def boot_faults(self) -> tuple[DriveStatus, ...]:
        """The drives :meth:`start` found in FAULT (statusword and error history read by SDO),
        before anything was reset; e.g. EMCY 0x8130 left by a host that stopped beating."""
        return self._boot_faults

    def statuses(self) -> tuple[DriveStatus, ...]:
        """Every drive as last heard (TxPDO1 statusword, heartbeat, EMCYs); cheap, sends nothing.

        While the drives are disabled no SYNC goes out, so the statusword is the last one of the
        previous control cycles: :meth:`read_statuses` reads it from the drives."""
        now = time.monotonic()
        with self._rx_lock:
            words = [sw if self._rx.tpdo1_count[k] else None for k, sw in enumerate(self._rx.statusword)]
        return tuple(self._status(k, now, words[k]) for k in range(self.n_axes))

    async def read_statuses(self) -> tuple[DriveStatus, ...]:
        """Every drive's statusword 0x6041 read by SDO (and, for a drive in FAULT, its newest error
        0x1003:01); a drive that does not answer is reported with the reason, not raised."""
        self._require_started()
        return await asyncio.to_thread(self._read_statuses_blocking, {})

    def other_master(self) -> tuple[ForeignTraffic, ...]:
        """Frames only a master sends, from another process or host, within the last
        ``master_listen_s`` (empty when ``master_listen_s`` is 0: not looked for)."""
        window = self.config.master_listen_s
        if window <= 0:
            return ()
        return self._master_watch.heard(time.monotonic() - window)

    def watch(self) -> WatchReport:
        """What changed since the previous call, cheap and non-blocking (for a hold cycle or a
        thread while the drives are idle): new EMCYs, a heartbeat lost or back, a drive that
        booted again (a power cycle: it is configured again on the next :meth:`enable` or
        :meth:`reset`) or left NMT OPERATIONAL, another master appearing."""
        now = time.monotonic()
        if not self._started:
            return WatchReport(now)
        events, dropped = self._receiver.take_events()
        with self._rx_lock:
            expected, seen = list(self._rx.heartbeat_t), list(self._rx.heartbeat_seen_t)
        beats = self._watcher.heartbeats(expected, seen, now)
        found = [*events, *beats, *self._watcher.masters(self._master_watch, now)]
        found.sort(key=lambda e: e.t)
        return WatchReport(now, tuple(found), dropped)

    def _status(
        self, axis: int, now: float, statusword: int | None, error_code: int = 0, problem: str = ""
    ) -> DriveStatus:
        return self._receiver.status(axis, now, self.config.drive_heartbeat_timeout_s, statusword, error_code, problem)

    def _read_statuses_blocking(self, problems: dict[int, str]) -> tuple[DriveStatus, ...]:
        """SDO read-back of every axis (worker thread); ``problems`` names axes known unreachable."""
        out = []
        for k in range(self.n_axes):
            problem, sw, code = problems.get(k, ""), None, 0
            if not problem:
                try:
                    sw = self._sdo.read(k, od.STATUSWORD)
                    if state_from_statusword(sw) in _FAULTY:
                        try:  # an empty history may abort the read (CiA 301: 0x08000024)
                            code = self._sdo.read(k, od.ERROR_HISTORY_NEWEST) & 0xFFFF
                        except SdoAbortError:
                            code = 0
                except _UNREACHABLE as exc:
                    problem = f"not read back: {exc}"
            out.append(self._status(k, time.monotonic(), sw, code, problem))
        return tuple(out)

    # ------------------------------------------------------------------ startup
    async def start(self) -> None:
        """Connect, listen for another master, reset and configure every drive in
        PRE-OPERATIONAL, read every statusword (:attr:`boot_faults`), then NMT start.

        Raises :class:`OtherMasterError` naming what was heard when another master is on the bus
        (nothing is sent then), :class:`SdoAbortError` naming object and code when a drive refuses
        a value, :class:`DriveConfigError` when a drive reads back a value that differs from the
        configuration, :class:`DriveTimeoutError` on a missing boot-up or SDO answer.
        """
        await asyncio.to_thread(self._start_blocking)

    def _start_blocking(self) -> None:
        net = self._network
        rcv = self._receiver
        connected = time.monotonic()
        net.connect()
        if self.config.master_listen_s > 0:
            time.sleep(self.config.master_listen_s)
            self._refuse_other_master("refusing to take the bus", since=connected)
        for axis, ac in enumerate(self.config.axes):
            node = canopen.RemoteNode(ac.node_id, canopen.ObjectDictionary())
            net.add_node(node)
            # canopen's heartbeat and EMCY parsers raise on short frames; use ours.
            net.unsubscribe(od.HEARTBEAT_BASE + ac.node_id, node.nmt.on_heartbeat)
            net.unsubscribe(od.EMCY_BASE + ac.node_id, node.emcy.on_emcy)
            node.sdo.RESPONSE_TIMEOUT = self.config.sdo_timeout_s
            self._sdo.attach(axis, node)
            rcv.axis_of[ac.node_id] = axis
            net.subscribe(od.HEARTBEAT_BASE + ac.node_id, rcv.on_heartbeat)
            net.subscribe(od.EMCY_BASE + ac.node_id, rcv.on_emcy)
            net.subscribe(od.TPDO_BASE[0] + ac.node_id, rcv.on_tpdo1)
            net.subscribe(od.TPDO_BASE[1] + ac.node_id, rcv.on_tpdo2)
        if self.config.reset_on_start:
            for ev in self._rx.booted:
                ev.clear()
            for ac in self.config.axes:
                self._send(od.NMT_COB, bytes([od.NMT_RESET_COMMUNICATION, ac.node_id]))
            deadline = time.monotonic() + self.config.bootup_timeout_s
            for axis, ev in enumerate(self._rx.booted):
                if not ev.wait(max(0.0, deadline - time.monotonic())):
                    node_id = self.config.axes[axis].node_id
                    raise DriveTimeoutError(
                        f"axis {axis} (node {node_id}): no boot-up within "
                        f"{self.config.bootup_timeout_s} s of NMT reset communication",
                        axis,
                    )
        for axis in range(self.n_axes):
            self._configure(axis, arm_consumer=True)
        self._consumer_armed = True
        self._boot_faults = tuple(s for s in self._read_statuses_blocking({}) if s.faulted)
        for status in self._boot_faults:
            logger.warning("in FAULT at start: %s", status.line())
        now = time.monotonic()
        with self._rx_lock:
            self._rx.last_frame_t = max(self._rx.last_frame_t, now)
        for ac in self.config.axes:
            self._send(od.NMT_COB, bytes([od.NMT_START, ac.node_id]))
        self._started = True

    def _refuse_other_master(self, what: str, since: float) -> None:
        """:class:`OtherMasterError` naming what was heard since ``since`` (monotonic), if anything."""
        refusal = self._master_watch.refusal(what, since, time.monotonic())
        if refusal is not None:
            raise refusal

    def _configure(self, axis: int, *, arm_consumer: bool) -> None:
        """Run the start-up plan of one axis in PRE-OPERATIONAL (:func:`~drivers.epos2.setup.startup_plan`);
        from then on a boot-up, a heartbeat out of OPERATIONAL or silence mark it as lost again."""
        self._sdo.run(axis, startup_plan(self.config.axes[axis], self.config, arm_consumer=arm_consumer))
        now = time.monotonic()
        with self._rx_lock:
            rx = self._rx
            rx.heartbeat_t[axis] = max(rx.heartbeat_t[axis], now)  # its (new) producer heartbeat's grace
            rx.operational_seen[axis] = False
            rx.configured[axis] = True
            rx.rebooted[axis] = rx.left_operational[axis] = False

    def _stale_axes(self) -> list[int]:
        """The axes that lost their configuration (booted again, silent, out of OPERATIONAL)."""
        now = time.monotonic()
        timeout = self.config.drive_heartbeat_timeout_s
        with self._rx_lock:
            return [k for k in range(self.n_axes) if self._rx.needs_configuration(k, now, timeout)]

    def _reconfigure_blocking(self, axes: Sequence[int], problems: dict[int, str] | None) -> list[int]:
        """Configure ``axes`` again (worker thread): NMT PRE-OPERATIONAL (PDO mappings are refused
        in OPERATIONAL), the start-up plan, NMT start. A drive that does not answer raises, or with
        ``problems`` is named there and skipped. Returns the axes configured."""
        done = []
        for k in axes:
            node = self.config.axes[k].node_id
            logger.warning(
                "axis %d (node %d): configuring it again (booted again, silent or out of OPERATIONAL)", k, node
            )
            with self._rx_lock:
                self._rx.configured[k] = False
            try:
                self._send(od.NMT_COB, bytes([od.NMT_PRE_OPERATIONAL, node]))
                self._configure(k, arm_consumer=self._consumer_armed)
            except _UNREACHABLE as exc:
                if problems is None:
                    raise
                problems[k] = f"not configured again: {exc}"
                continue
            self._send(od.NMT_COB, bytes([od.NMT_START, node]))
            done.append(k)
        return done

    async def write_object(self, axis: int, entry: od.Entry, value: int) -> None:
        """SDO download of ``value`` to ``entry`` on ``axis`` (in a worker thread)."""
        await asyncio.to_thread(self._sdo.write, axis, entry, value)

    async def read_object(self, axis: int, entry: od.Entry) -> int:
        """SDO upload of ``entry`` from ``axis`` (in a worker thread)."""
        return await asyncio.to_thread(self._sdo.read, axis, entry)

    # ------------------------------------------------------------------ CiA 402 sequences
    async def enable(self) -> None:
        """Bring every axis to OPERATION ENABLED with zero target velocity.

        Refused with :class:`OtherMasterError` (nothing sent) when another master was heard within
        the last ``master_listen_s``. A drive that lost its configuration (booted again after a
        power cycle, silent, or out of NMT OPERATIONAL) is configured again first. Axes in QUICK
        STOP ACTIVE are re-enabled (transition 16). An axis in FAULT makes this raise
        :class:`DriveFaultError`; call :meth:`reset` first.
        """
        self._require_started()
        window = self.config.master_listen_s
        if window > 0:
            self._refuse_other_master("refusing to enable", since=time.monotonic() - window)
        self._host_beat.stop()  # from here on the control loop's heartbeat is the one the drives watch
        stale = self._stale_axes()
        if stale:
            await asyncio.to_thread(self._reconfigure_blocking, stale, None)
        if not self._consumer_armed:
            for axis in range(self.n_axes):
                await self.write_object(axis, od.CONSUMER_HEARTBEAT_1, self.config.consumer_heartbeat_value)
            self._consumer_armed = True
        self._stopping = False
        self._supervisor.bus_silent = None
        await sequences.drive_to(self._cycle, State.OPERATION_ENABLED, "enable")
        self._supervisor.rearm()  # re-armed by the first tick
        self._enabled = True

    async def disable(self) -> None:
        """Ramp every axis to standstill, then shutdown and disable voltage; disarm 0x1016.

        After this the host may stop ticking without faulting the drives; it beats from a thread
        instead (another host hears it). After a fault (the axes were commanded to quick stop) no
        axis is re-enabled on the way; axes in FAULT stay there (power stage off) while the others
        are disabled.
        """
        await self._disable(())

    async def _disable(self, ignore: Collection[int]) -> None:
        self._require_started()
        self._enabled = False
        await sequences.ramp_to_standstill(self._cycle, stopping=self._stopping, ignore=ignore)
        await sequences.drive_to(self._cycle, State.READY_TO_SWITCH_ON, "shutdown", leave_faulted=True, ignore=ignore)
        await sequences.drive_to(
            self._cycle, State.SWITCH_ON_DISABLED, "disable voltage", leave_faulted=True, ignore=ignore
        )
        failed: DriveError | None = None
        for axis in range(self.n_axes):
            if axis in ignore:
                continue
            try:
                await self.write_object(axis, od.CONSUMER_HEARTBEAT_1, 0)
            except DriveError as exc:
                failed = failed or exc
        if failed is not None:
            raise failed
        self._consumer_armed = False
        self._host_beat.start()

    async def reset(self) -> ResetReport:
        """Bring every drive back to a state it can be enabled from, and report what it found.

        1. drives that lost their configuration (booted again after a power cycle, silent, out of
           NMT OPERATIONAL) are configured again (a drive that does not answer is named, skipped);
        2. every axis in FAULT is fault-reset (controlword 0x0000 then 0x0080), the others held in
           quick stop;
        3. every axis is disabled (SWITCH ON DISABLED, consumer heartbeat disarmed: nobody needs
           to tick);
        4. every drive's statusword is read back by SDO (and a faulted one's error history).

        A drive still in FAULT (its cause is present), unreachable or not configured is in
        :attr:`ResetReport.not_ready`, with its EMCY; nothing is raised for it. Raises only when
        the bus itself is gone (:class:`BusError`, or :class:`DriveLostError` "CAN bus silent").
        """
        self._require_started()
        self._require_bus("reset")
        self._enabled = False
        problems: dict[int, str] = {}
        notes: list[str] = []
        stale = self._stale_axes()
        again = await asyncio.to_thread(self._reconfigure_blocking, stale, problems) if stale else []
        try:
            await sequences.reset_faults(self._cycle, ignore=problems.keys())
        except DriveTimeoutError as exc:
            notes.append(str(exc))  # the read-back names the drives still in FAULT
        with self._rx_lock:
            self._rx.emcy.clear()
        self._supervisor.clear_faults()
        try:
            await self._disable(problems.keys())
        except DriveLostError:
            raise  # the bus went silent: nothing can be confirmed
        except (DriveTimeoutError, DriveFaultError, SdoAbortError) as exc:
            notes.append(f"disable: {exc}")
        statuses = await asyncio.to_thread(self._read_statuses_blocking, problems)
        report = ResetReport(statuses, tuple(again), tuple(notes))
        logger.info("reset: %s", report.summary())
        return report

    async def fault_reset(self) -> None:
        """:meth:`reset`, raising when a drive is not ready afterwards: :class:`DriveFaultError`
        for a drive still in FAULT (its EMCY named), else :class:`DriveTimeoutError` naming why."""
        report = await self.reset()
        if report.ok:
            return
        bad = report.not_ready[0]
        if bad.faulted:
            raise DriveFaultError(bad.axis, bad.node_id, bad.fault_code)
        raise DriveTimeoutError(f"fault reset: {report.summary()}", bad.axis)

    def homing_axes(self) -> tuple[int, ...]:
        """The axes that have a homing configuration (``AxisConfig.homing``)."""
        return tuple(k for k, a in enumerate(self.config.axes) if a.homing is not None)

    async def home(self, axes: Sequence[int] | None = None) -> list[HomingResult]:
        """Home ``axes`` (default: every axis with a homing configuration) with the EPOS2's Homing
        Mode, all at once, then go back to Profile Velocity Mode at standstill.

        Needs :meth:`enable` first. The other axes hold velocity 0 meanwhile. Returns where each
        homed axis is (encoder and joint). Raises :class:`DriveConfigError` for an axis without a
        homing configuration, :class:`~drivers.errors.HomingError` (bit 13) or
        :class:`~drivers.errors.HomingTimeoutError` (the axis's ``homing.timeout_s``; the axes were
        halted), or the errors of the other sequences (fault, lost drive, bus). Profile Velocity
        Mode is restored whatever happened, unless the bus is gone.
        """
        self._require_started()
        if not self._enabled or self._stopping:
            raise DriveCommandError("home() needs the axes enabled (enable() first)")
        chosen = self.homing_axes() if axes is None else tuple(dict.fromkeys(axes))
        plans: dict[int, HomingConfig] = {}
        for k in chosen:
            if not 0 <= k < self.n_axes:
                raise DriveCommandError(f"home(): no axis {k} (axes 0..{self.n_axes - 1})")
            h = self.config.axes[k].homing
            if h is None:
                raise DriveConfigError(
                    f"axis {k} (node {self.config.axes[k].node_id}): no homing configured (drives.axes[].homing)"
                )
            plans[k] = h
        if not plans:
            return []
        t0 = time.monotonic()
        failed = True
        try:
            for k in plans:
                await asyncio.to_thread(self._sdo.run, k, homing_plan(self.config.axes[k]))
            durations = await run_homing(
                self._cycle, self._receiver.statuswords, plans, [a.node_id for a in self.config.axes]
            )
            failed = False
        finally:
            if self._bus_lost is None and self._supervisor.bus_silent is None:
                for k in plans:
                    try:
                        await asyncio.to_thread(self._sdo.run, k, velocity_mode_plan())
                    except DriveError as exc:
                        logger.error("axis %d: back to Profile Velocity Mode after homing failed: %s", k, exc)
                        if not failed:  # else the homing failure is the news
                            raise
            self._supervisor.rearm()
        results = []
        for k, h in plans.items():
            qc = await self.read_object(k, od.POSITION_ACTUAL)
            r = HomingResult(
                axis=k,
                node_id=self.config.axes[k].node_id,
                method=h.method,
                position_qc=qc,
                q_rad=self.joints.joint_rad(k, qc),
                duration_s=durations.get(k, time.monotonic() - t0),
            )
            logger.info("%s", r.line(), extra={"EBPLAN_AXIS": k, "EBPLAN_NODE_ID": r.node_id})
            results.append(r)
        return results

    def quick_stop(self) -> None:
        """Command every axis to quick stop (controlword 0x0002, the quick-stop deceleration) from
        the next tick on, the commanded velocities ignored, as after a fault; :meth:`disable` then
        keeps the quick stop to standstill. :meth:`enable` ends it."""
        self._stopping = True

    def _fault_of(self, axis: int) -> DriveFaultError:
        code, reg = self._receiver.last_emcy(axis)
        self._supervisor.faulted[axis] = True
        return DriveFaultError(axis, self.config.axes[axis].node_id, code, reg)

    def _stop_note(self) -> str:
        return f"the drives stop on their consumer heartbeat ({self.config.consumer_heartbeat_ms} ms)"

    def _require_bus(self, what: str) -> None:
        """Raise when nothing can be commanded or confirmed any more: the bus was lost
        (:class:`BusError`) or found silent (:class:`DriveLostError`)."""
        if self._bus_lost is not None:
            raise BusError(f"{what}: CAN bus lost ({self._bus_lost}); {self._stop_note()}")
        silent = self._supervisor.bus_silent
        if silent is not None:
            raise DriveLostError(f"{what}: {silent}; standstill cannot be confirmed; {self._stop_note()}")

    def _require_heard(self, what: str) -> None:
        """After a SYNC and its bounded wait: no frame from any drive for longer than
        ``drive_heartbeat_timeout_s`` latches the bus as silent and raises :class:`DriveLostError`
        (checked after the wait, so that a stall of this process alone, with frames still queued
        for the receive thread, is not taken for a silent bus)."""
        quiet = self._receiver.quiet_s(time.monotonic())
        if quiet > self.config.drive_heartbeat_timeout_s:
            self._supervisor.bus_silent = f"CAN bus silent: no frame from any drive for {quiet:.3f} s"
            self._require_bus(what)

    async def _sync_and_wait(self) -> tuple[float, list[State]]:
        """Start a non-control cycle: SYNC and heartbeat, then wait (bounded) for the answers."""
        t0 = time.monotonic()
        before = self._receiver.tpdo_counts()
        self._send_sync_and_heartbeat()
        limit = t0 + min(0.5 * self.config.consumer_heartbeat_ms / 1000.0, 0.2)
        while time.monotonic() < limit:
            counts = self._receiver.tpdo_counts()
            if all(c > b for c, b in zip(counts, before, strict=True)):
                break
            await asyncio.sleep(0.001)
        return t0, [state_from_statusword(sw) for sw in self._receiver.statuswords()]

    async def _finish_cycle(self, t0: float, controlwords: Sequence[int]) -> None:
        """End a non-control cycle: RxPDOs with zero velocity, then sleep out the period."""
        for axis, cw in enumerate(controlwords):
            self._send_rpdo(axis, cw, 0)
        rest = self.sync_period_s - (time.monotonic() - t0)
        await asyncio.sleep(max(0.0, rest))

    # ------------------------------------------------------------------ the control tick
    def tick(self, velocities_rad_s: Sequence[float] | F64, out: Feedback | None = None) -> Feedback:
        """One control period: SYNC, heartbeat, feedback snapshot, fault checks, RxPDOs.

        :param velocities_rad_s: target joint velocities [rad/s], one per axis.
        :param out: feedback buffers to write (default :attr:`feedback`).
        :returns: ``out`` with the latest feedback (answers to the previous SYNC).
        :raises DriveFaultError: a drive reported a fault (EMCY or statusword); all axes were
            commanded to quick stop before raising.
        :raises DriveLostError: a drive heartbeat stopped or a drive left OPERATION ENABLED.
        :raises DriveCommandError: wrong number of velocities, or a non-finite one (all axes
            were commanded to zero velocity).
        """
        fb = self.feedback if out is None else out
        n = self.n_axes
        if len(velocities_rad_s) != n:
            raise DriveCommandError(f"expected {n} velocities, got {len(velocities_rad_s)}")
        if not self._enabled and not self._stopping:
            raise DriveCommandError("tick() before enable()")
        self._send_sync_and_heartbeat()
        fb.sync_count = self._sync_count
        rx = self._rx
        snap = self._snap
        with self._rx_lock:
            for k in range(n):
                self._pos[k] = rx.position_qc[k]
                self._vel[k] = rx.velocity_rpm[k]
                self._cur[k] = rx.current_ma[k]
                fb.statusword[k] = snap.statusword[k] = rx.statusword[k]
                snap.heartbeat_t[k] = rx.heartbeat_t[k]
                snap.heartbeat_state[k] = rx.heartbeat_state[k]
                snap.operational_seen[k] = rx.operational_seen[k]
                snap.tpdo1_count[k] = rx.tpdo1_count[k]
            snap.last_frame_t = rx.last_frame_t
            snap.emcy = rx.emcy.popleft() if rx.emcy else None
            snap.queued_emcy = tuple(rx.emcy) if rx.emcy else ()
        snap.stopping = self._stopping
        joints = self.joints
        joints.positions(self._pos, out=fb.q_rad)
        joints.velocities(self._vel, out=fb.qd_rad_s)
        joints.currents(self._cur, out=fb.current_a)
        self._energy.update(fb.current_a, fb.qd_rad_s, self.sync_period_s)
        fb.energy_a_rad = self._energy.total

        verdict = self._supervisor.check(snap, time.monotonic())
        if verdict.reported_emcy_axis is not None:
            self._receiver.last_emcy(verdict.reported_emcy_axis)  # reported: drop them from the queue
        error = verdict.error
        if error is not None or self._stopping:
            self._stopping = True
            for k in range(n):
                self._send_rpdo(k, Controlword.QUICK_STOP, 0)
            if error is not None:
                raise error
            return fb
        bad = False
        for k in range(n):
            v = float(velocities_rad_s[k])
            if not math.isfinite(v):
                bad = True
                break
        cw = Controlword.ENABLE_OPERATION
        for k in range(n):
            rpm = 0
            if not bad:
                rpm = joints.command_rpm(k, float(velocities_rad_s[k]))
                lim = self._max_rpm[k]
                rpm = lim if rpm > lim else (-lim if rpm < -lim else rpm)
            self._send_rpdo(k, cw, rpm)
        if bad:
            raise DriveCommandError("non-finite velocity command; all axes commanded to 0")
        return fb

    # ------------------------------------------------------------------ frames
    def _send(self, cob: int, data: bytes) -> None:
        try:
            self._network.send_message(cob, data)
        except (can.CanError, OSError) as exc:
            # socket closed/reset (OSError from the socketcand client's sendall), or the receive
            # thread stopped by an error (canopen re-raises it on every send): the bus is gone.
            cause = cause_text(exc)
            if self._bus_lost is None:
                self._bus_lost = f"cannot send 0x{cob:03X}: {cause}"
            self._stopping = True
            raise BusError(f"CAN bus lost: cannot send 0x{cob:03X}: {cause}") from exc

    def _send_sync_and_heartbeat(self) -> None:
        self._send(od.SYNC_COB, b"")
        self._sync_count += 1
        self._send(self._hb_cob, _HEARTBEAT_OPERATIONAL)

    def _send_host_heartbeat(self) -> None:
        self._send(self._hb_cob, _HEARTBEAT_OPERATIONAL)

    def _send_rpdo(self, axis: int, controlword: int, rpm: int) -> None:
        buf = self._rpdo_buf[axis]
        od.RPDO1_STRUCT.pack_into(buf, 0, controlword, rpm)
        self._send(self._rpdo_cob[axis], bytes(buf))

    def _require_started(self) -> None:
        if not self._started:
            raise DriveCommandError("start() first")

    # ------------------------------------------------------------------ shutdown
    async def close(self) -> None:
        """Disarm the drives' consumer heartbeat (best effort) and release the bus.

        With the bus lost or found silent the disarm is skipped (it cannot arrive; the drives are
        or will be stopped by that very heartbeat)."""
        self._host_beat.stop()
        if self._started and self._consumer_armed:
            try:
                self._require_bus("close")
            except DriveError as exc:
                logger.warning("%s", exc)
                self._consumer_armed = False
        if self._started and self._consumer_armed:
            for axis in range(self.n_axes):
                try:
                    await self.write_object(axis, od.CONSUMER_HEARTBEAT_1, 0)
                except DriveError as exc:
                    logger.warning("close: axis %d: %s", axis, exc)
            self._consumer_armed = False
        self._started = False
        await asyncio.to_thread(self._disconnect)

    def _disconnect(self) -> None:
        try:
            self._network.disconnect()  # stops the receive thread, shuts the bus down, then
        except (can.CanError, OSError) as exc:  # re-raises what stopped that thread, if anything
            if self._bus_lost is not None:
                logger.info("disconnect after the bus was lost: %s", cause_text(exc))
                return
            raise BusError(f"disconnect: {cause_text(exc)}") from exc


def rpm_from_rad_s(qd_rad_s: float, gear_ratio: float) -> int:
    """Motor rpm for a joint velocity [rad/s] through ``gear_ratio`` (rounded)."""
    return round(qd_rad_s * gear_ratio * 60.0 / _TWO_PI)
