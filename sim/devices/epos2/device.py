"""One simulated maxon EPOS2 (strict canopen ``LocalNode`` + device logic).

The object dictionary is the project's EDS (``drivers/epos2/epos2.eds``) for the configured
model, served by :class:`~sim.devices.epos2.od.StrictEpos2Node`, which refuses what a real EPOS2
refuses with its abort codes. canopen's ``LocalNode`` gives an SDO server, NMT heartbeat producer
and EMCY producer; this module adds what the library leaves out (``docs/epos2-canopen.md`` §3):

- RPDO → object dictionary (type 255 at once, 1..240 latched until SYNC), TPDOs read from the
  object dictionary: synchronous ones on SYNC, event-driven ones (254/255) when their data
  changes, at most once per inhibit time (0x18xx:03, 100 µs units); PDO configuration re-read
  from the OD at NMT start;
- NMT reset node / reset communication with boot-up, restoring the *saved* parameters
  (0x1010:01 = "save" snapshots the OD; an unsaved mapping is lost on reset; reset communication
  restores 0x1000..0x1FFF only). The drive starts from *stored settings* (:class:`SimAxisConfig`:
  the encoder it was set up with) that survive both;
- the CiA 402 state machine with EPOS statusword values (:mod:`drivers.cia402`), Profile
  Velocity Mode ramps (0x6083/0x6084/0x607F), halt, quick stop (0x6085);
- the fault reaction of 0x605E (0: power off at once, 1: ramp with 0x6084, 2: with 0x6085),
  then FAULT; the error history 0x1003 (newest first) and the error register 0x1001;
- heartbeat consumer (0x1016): a silent host sends EMCY 0x8130 (register 0x11), then the
  reaction stored in 0x6007: 0 none (the motor keeps the last target velocity), 1 the fault
  reaction above, 2 disable voltage (SWITCH ON DISABLED), 3 quick stop (QUICK STOP ACTIVE).
  The simulator's factory value is 0, so only the driver's write makes a silent host stop it;
- a power cycle (:meth:`SimEpos2.power_off` / :meth:`SimEpos2.power_on`): silent while off,
  then a boot as after a reset node (no heartbeat: 0x1017 is back at its default 0).

The drive lives in a :class:`DriveHost` (:class:`~sim.devices.epos2.drive_set.SimEpos2Set`): its
lock, its canopen network and its best-effort send. Fidelity gaps: no EMCY 0x8210 on a wrong
RPDO length, no current loop (0x605E = 0 ends the demand at once, the plant still decelerates
with its own lag), no node guarding, no bus-off (inject the EMCY instead); the encoder keeps
counting through a power cycle (a real incremental encoder restarts at 0).

Current limit: the output current limit 0x6410:02 (the model's default, or what the host wrote)
is :attr:`SimEpos2.output_current_limit_a`; the set hands it to a plant that saturates
(``limit_current``, :mod:`sim.plants.velocity_robot`), so the motor current never exceeds it.
Not modelled: the I²t reduction to the continuous current 0x6410:01 over the winding's thermal
time constant 0x6410:05.
"""

from __future__ import annotations

import copy
import functools
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import canopen
from canopen import objectdictionary as cod

from drivers import od
from drivers.cia402 import Command, State, decode_command, device_transition, epos_statusword
from sim.devices.epos2.homing import HomeReference, SimHoming
from sim.devices.epos2.od import StrictEpos2Node, build_object_dictionary

_FILTER_TAU_S = 1.0 / (2.0 * math.pi * 5.0)  # 0x2028 / 0x2027: 5 Hz first-order low-pass
_QC_PER_REV = 4
_HISTORY = 5  # 0x1003:01..05
_EMCY_REGISTER_COMMUNICATION = 0x11  # generic + communication error bits of 0x1001
_SW_HOMED = 0x8000  # statusword bit 15 (EPOS): the position is referenced by a homing since power-up


class DriveHost(Protocol):
    """What a simulated drive needs from the set it belongs to."""

    @property
    def lock(self) -> threading.RLock:
        """Guards every drive of the set (callbacks, physics thread)."""
        ...

    @property
    def network(self) -> canopen.Network:
        """The canopen network of the set's bus."""
        ...

    def send_best_effort(self, send: Callable[[], object]) -> None:
        """Call ``send``; a bus that is gone is counted, not raised."""
        ...


@dataclass(frozen=True, slots=True)
class SimAxisConfig:
    """One simulated axis: node id, the motor/joint relation used to report feedback, and the
    settings stored on the drive when it was set up (model, encoder)."""

    node_id: int
    gear_ratio: float = 1.0
    encoder_lines: int = 500  #: stored in 0x2210:01; positions are reported in 4 × lines per rev
    model: str = "70/10"  #: EPOS2 model (identity, 0x6410 ranges)
    sensor_type: int = 1  #: stored in 0x2210:02
    sensor_polarity: int = 0  #: stored in 0x2210:04
    #: the homing hardware: switch, index (raw motor qc; sim.devices.epos2.homing)
    home: HomeReference = field(default_factory=HomeReference)


@dataclass(slots=True)
class _Pdo:
    cob: int
    trans: int
    entries: list[tuple[int, int, int]]  # index, subindex, bytes
    inhibit_s: float = 0.0  # event-driven TPDOs: minimum time between two frames
    last: bytes | None = None  # event-driven TPDOs: the payload sent last
    last_t: float = -math.inf

    @property
    def size(self) -> int:
        return sum(n for _, _, n in self.entries)


class SimEpos2:
    """One simulated EPOS2: object dictionary, CiA 402 device and PVM profile generator."""

    def __init__(self, drives: DriveHost, cfg: SimAxisConfig) -> None:
        self.cfg = cfg
        self.node_id = cfg.node_id
        self._set = drives
        self.node = StrictEpos2Node(
            cfg.node_id, build_object_dictionary(cfg.node_id, cfg.model), lambda: self.nmt_state
        )
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self._saved: dict[int, dict[int, bytes]] = {}
        self.error_history: list[int] = []  #: 0x1003: EMCY codes of the faults, newest first
        for entry, value in (
            (od.ENCODER_PULSES, cfg.encoder_lines),
            (od.SENSOR_TYPE, cfg.sensor_type),
            (od.SENSOR_POLARITY, cfg.sensor_polarity),
        ):
            self.store_setting(entry, value)
        #: 0x6410:02, the output (peak) current limit [A]: the motor current never exceeds it
        self.output_current_limit_a = self._get(od.MOTOR_OUTPUT_CURRENT) / 1000.0
        self.state = State.NOT_READY_TO_SWITCH_ON  #: CiA 402 state
        self.controlword = 0
        self.error_code = 0
        self.error_register = 0
        self.emcy_log: list[tuple[float, int]] = []  #: (monotonic time, EMCY code) sent
        self.malformed_frames = 0  #: RPDOs of the wrong length, ignored
        self.heartbeat_fault_latency_s: float | None = None  #: silence seen when 0x8130 fired
        self._reset_application()
        self._rpdos: dict[int, _Pdo] = {}
        self._tpdos: list[_Pdo] = []
        self._sync_pending: list[tuple[_Pdo, bytes]] = []
        self._sync_counter = 0
        self._consumer_cob: int | None = None
        self._consumer_s = 0.0
        self._hb_last = 0.0
        self._hb_armed = False
        self._persistent_fault = False
        self.tpdo_frozen = False  #: fault injection: TPDOs no longer sent (feedback frozen)
        self.powered = True  #: fault injection: off, the drive neither answers nor sends anything

    # ------------------------------------------------------------------ power
    def power_off(self) -> None:
        """Cut the drive's supply (set lock held): it goes silent at once — no heartbeat, TPDO,
        EMCY or SDO answer; NMT, SYNC and RPDOs are not heard — and its motor coasts."""
        if not self.powered:
            return
        self.powered = False
        self.node.nmt.stop_heartbeat()
        self._set.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        self._hb_armed = False
        self.demand_rpm = 0.0
        self._sync_pending = []

    def power_on(self) -> None:
        """Restore the supply (set lock held): the drive boots as from the factory or its last
        *store* (0x1010) — boot-up frame, PRE-OPERATIONAL, SWITCH ON DISABLED, no PDO mapping or
        heartbeat the host wrote since (an EPOS2's 0x1017 defaults to 0: no heartbeat at all)."""
        if self.powered:
            return
        self.powered = True
        self._set.network.subscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        self.reset(application=True)

    # ------------------------------------------------------------------ state
    def _reset_application(self) -> None:
        self.mode = 1
        self.target_rpm = 0
        self.demand_rpm = 0.0
        self.vmax = 25000
        self.acc = 10000
        self.dec = 10000
        self.qs_dec = 10000
        self.position_qc = 0.0
        self.raw_qc = 0.0  #: the motor angle the encoder counted since power-up, before homing's shift
        #: Homing Mode (6); a reset node forgets the home (the plant keeps its motor angle)
        self.homing = SimHoming(self.cfg.home, _QC_PER_REV * self.cfg.encoder_lines)
        self.velocity_rpm = 0.0
        self.velocity_avg_rpm = 0.0
        self.current_ma = 0.0
        self.current_avg_ma = 0.0

    def _reload_params(self) -> None:
        g = self._get
        self.mode = g(od.MODES_OF_OPERATION)
        self.target_rpm = g(od.TARGET_VELOCITY)
        self.vmax = g(od.MAX_PROFILE_VELOCITY)
        self.acc = g(od.PROFILE_ACCELERATION)
        self.dec = g(od.PROFILE_DECELERATION)
        self.qs_dec = g(od.QUICK_STOP_DECELERATION)
        self.output_current_limit_a = g(od.MOTOR_OUTPUT_CURRENT) / 1000.0
        self._set_consumer(g(od.CONSUMER_HEARTBEAT_1))

    def _get(self, e: od.Entry) -> int:
        return e.decode(self.node.get_data(e.index, e.subindex))

    def store_setting(self, entry: od.Entry, value: int) -> None:
        """Make ``value`` a stored setting of this drive, as a configuration tool leaves it (value
        and non-volatile copy, so it survives resets), bypassing the SDO server's rules. For
        tests: another encoder, another notation, 0x6007 at "no action"."""
        with self._set.lock:
            data = entry.encode(value)
            self.node.data_store.setdefault(entry.index, {})[entry.subindex] = data
            self._saved.setdefault(entry.index, {})[entry.subindex] = data
            if entry == od.MOTOR_OUTPUT_CURRENT:
                self.output_current_limit_a = value / 1000.0

    def setting(self, entry: od.Entry) -> int:
        """The value the drive holds for ``entry`` (live values included)."""
        with self._set.lock:
            return self._get(entry)

    @property
    def nmt_state(self) -> str:
        """NMT state as canopen names it ('PRE-OPERATIONAL', 'OPERATIONAL', ...)."""
        return str(self.node.nmt.state)

    @property
    def statusword(self) -> int:
        """0x6041 as the EPOS2 reports it."""
        enabled = self.state is State.OPERATION_ENABLED
        remote = self.nmt_state == "OPERATIONAL"
        h = self.homing
        if enabled and self.mode == od.MODE_HOMING:  # bits 10/12/13 as CiA 402 Homing Mode has them
            sw = epos_statusword(self.state, remote=remote, target_reached=False, speed_zero=False)
            stopped = not h.active and abs(self.demand_rpm) < 1e-9
            sw |= (0x0400 if stopped else 0) | (od.SW_HOMING_ATTAINED if h.attained else 0)
            sw |= od.SW_HOMING_ERROR if h.error else 0
        else:
            target = self.target_rpm if enabled and not self.controlword & 0x100 else 0
            target = max(-self.vmax, min(self.vmax, target))
            sw = epos_statusword(
                self.state,
                remote=remote,
                target_reached=abs(self.velocity_rpm - target) < 5.0,
                speed_zero=abs(self.velocity_rpm) < 1.0,
            )
        return sw | (_SW_HOMED if h.homed else 0)

    # ------------------------------------------------------------------ OD callbacks
    def _on_read(self, index: int, subindex: int, od: cod.ODVariable) -> int | None:
        with self._set.lock:
            return self._live(index, subindex)

    def _live(self, index: int, subindex: int) -> int | None:
        if index == 0x6041:
            return self.statusword
        if index == 0x6061:
            return self.mode
        if index == 0x6064:
            return round(self.position_qc)
        if index == 0x606B:
            return round(self.demand_rpm)
        if index == 0x606C:
            return round(self.velocity_rpm)
        if index == 0x2028:
            return round(self.velocity_avg_rpm)
        if index == 0x6078:
            return max(-32768, min(32767, round(self.current_ma)))
        if index == 0x2027:
            return max(-32768, min(32767, round(self.current_avg_ma)))
        if index == 0x1001:
            return self.error_register
        if index == 0x1003:
            if subindex == 0:
                return len(self.error_history)
            return self.error_history[subindex - 1] if subindex <= len(self.error_history) else 0
        return None

    def _on_write(self, index: int, subindex: int, od: cod.ODVariable, data: bytes) -> None:
        with self._set.lock:
            self._write(index, subindex, od, bytes(data))

    def _write(self, index: int, subindex: int, var: cod.ODVariable, data: bytes) -> None:
        """Side effects of a write the strict node accepted (its rules ran first)."""
        value = int(var.decode_raw(data))
        if index == od.CONTROLWORD.index:
            self._on_controlword(value)
        elif index == od.TARGET_VELOCITY.index:
            self.target_rpm = value
        elif index == od.MODES_OF_OPERATION.index:
            self.mode = value
        elif index == od.MAX_PROFILE_VELOCITY.index:
            self.vmax = value
        elif index == od.PROFILE_ACCELERATION.index:
            self.acc = value
        elif index == od.PROFILE_DECELERATION.index:
            self.dec = value
        elif index == od.QUICK_STOP_DECELERATION.index:
            self.qs_dec = value
        elif (index, subindex) == (od.MOTOR_OUTPUT_CURRENT.index, od.MOTOR_OUTPUT_CURRENT.subindex):
            self.output_current_limit_a = value / 1000.0
        elif (index, subindex) == (0x1010, 1):
            self._saved = copy.deepcopy(self.node.data_store)
        elif (index, subindex) == (0x1011, 1):
            self._saved = {}
        elif (index, subindex) == (0x1016, 1):
            self._set_consumer(value)
        elif (index, subindex) == (0x1003, 0):
            self.error_history.clear()  # writing 0 (the only value the EDS allows) clears it

    def _set_consumer(self, value: int) -> None:
        net = self._set.network
        if self._consumer_cob is not None:
            net.unsubscribe(self._consumer_cob, self._on_host_heartbeat)
            self._consumer_cob = None
        ms = value & 0xFFFF
        self._consumer_s = ms / 1000.0
        self._hb_armed = False
        if ms:
            self._consumer_cob = od.HEARTBEAT_BASE + ((value >> 16) & 0x7F)
            net.subscribe(self._consumer_cob, self._on_host_heartbeat)

    def _on_controlword(self, cw: int) -> None:
        cmd = decode_command(cw, self.controlword)
        previous, self.controlword = self.controlword, cw
        if self.mode == od.MODE_HOMING and self.state is State.OPERATION_ENABLED:
            start = od.CW_HOMING_START
            if cw & 0x100 or (previous & start and not cw & start):
                self.homing.interrupt()  # halt, or bit 4 falling
            elif cw & start and not previous & start and cmd is Command.ENABLE_OPERATION:
                self.homing.start(
                    self._get(od.HOMING_METHOD),
                    self._get(od.HOMING_SPEED_SWITCH),
                    self._get(od.HOMING_SPEED_ZERO),
                    self._get(od.HOME_OFFSET),
                    self.raw_qc,
                )
        if cmd is Command.FAULT_RESET and self.state is State.FAULT:
            if self._fault_cause_present():
                return
            self.error_code = 0
            self.error_register = 0
            self._emcy(0x0000, 0)
        self.state = device_transition(self.state, cmd)

    def _fault_cause_present(self) -> bool:
        if self._persistent_fault:
            return True
        if self.error_code == od.EMCY_HEARTBEAT:
            return time.monotonic() - self._hb_last > self._consumer_s
        return False

    # ------------------------------------------------------------------ frames
    def _on_host_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._set.lock:
            if not self.powered:
                return
            self._hb_last = time.monotonic()
            self._hb_armed = self._consumer_s > 0

    def on_nmt(self, cmd: int) -> None:
        """Handle an NMT command addressed to this node (called with the set lock held)."""
        if not self.powered:
            return
        nmt = self.node.nmt
        if cmd == od.NMT_START:
            if self.nmt_state in ("PRE-OPERATIONAL", "STOPPED"):
                self._apply_pdo_config()
                nmt.send_command(od.NMT_START)
        elif cmd in (od.NMT_STOP, od.NMT_PRE_OPERATIONAL):
            nmt.send_command(cmd)
        elif cmd in (od.NMT_RESET_NODE, od.NMT_RESET_COMMUNICATION):
            self.reset(application=cmd == od.NMT_RESET_NODE)

    def reset(self, *, application: bool) -> None:
        """Reset node (``application``) or communication: restore saved objects, boot up."""
        store = self.node.data_store
        saved = copy.deepcopy(self._saved)
        for index in list(store):
            if application or 0x1000 <= index <= 0x1FFF:
                del store[index]
        for index, subs in saved.items():
            if application or 0x1000 <= index <= 0x1FFF:
                store[index] = dict(subs)
        self._unsubscribe_rpdos()
        self._tpdos = []
        if application:
            self._reset_application()
            self.state = State.SWITCH_ON_DISABLED
            self.error_code = self.error_register = 0
            self.error_history.clear()
            self._persistent_fault = False
        self._reload_params()
        self.node.nmt.send_command(od.NMT_RESET_COMMUNICATION)  # boot-up frame
        self.node.nmt.send_command(od.NMT_PRE_OPERATIONAL)

    def _unsubscribe_rpdos(self) -> None:
        for cob in self._rpdos:
            self._set.network.unsubscribe(cob, self._on_rpdo)
        self._rpdos = {}

    def _apply_pdo_config(self) -> None:
        self._unsubscribe_rpdos()
        self._tpdos = []
        layout = [(c, m, True) for c, m in zip(od.RPDO_COMM, od.RPDO_MAP, strict=True)]
        layout += [(c, m, False) for c, m in zip(od.TPDO_COMM, od.TPDO_MAP, strict=True)]
        for comm, mapping, is_rx in layout:
            cob = self._get(od.Entry(comm, 1, "I", ""))
            if cob & od.PDO_INVALID:
                continue
            trans = self._get(od.Entry(comm, 2, "B", ""))
            count = self._get(od.Entry(mapping, 0, "B", ""))
            entries = []
            for k in range(1, count + 1):
                m = self._get(od.Entry(mapping, k, "I", ""))
                entries.append((m >> 16, (m >> 8) & 0xFF, (m & 0xFF) // 8))
            pdo = _Pdo(cob & 0x7FF, trans, entries)
            if not is_rx:
                pdo.inhibit_s = self._get(od.Entry(comm, 3, "H", "")) * 100e-6
            if is_rx:
                self._rpdos[pdo.cob] = pdo
                self._set.network.subscribe(pdo.cob, self._on_rpdo)
            else:
                self._tpdos.append(pdo)

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._set.lock:
            pdo = self._rpdos.get(can_id)
            if pdo is None or not self.powered or self.nmt_state != "OPERATIONAL":
                return
            if len(data) != pdo.size:
                self.malformed_frames += 1
                return
            if 1 <= pdo.trans <= 240:
                self._sync_pending.append((pdo, bytes(data)))
            else:
                self._apply_rpdo(pdo, bytes(data))

    def _apply_rpdo(self, pdo: _Pdo, data: bytes) -> None:
        off = 0
        for index, sub, n in pdo.entries:
            try:
                self.node.set_data(index, sub, data[off : off + n])
            except canopen.SdoAbortedError:
                self.malformed_frames += 1
            off += n

    def on_sync(self) -> None:
        """Apply latched RPDOs and send the synchronous TPDOs (set lock held)."""
        if not self.powered or self.nmt_state != "OPERATIONAL":
            return
        pending, self._sync_pending = self._sync_pending, []
        for pdo, data in pending:
            self._apply_rpdo(pdo, data)
        self._sync_counter += 1
        if self.tpdo_frozen:
            return
        for pdo in self._tpdos:
            if 1 <= pdo.trans <= 240 and self._sync_counter % pdo.trans == 0:
                payload = b"".join(self.node.get_data(i, s) for i, s, _ in pdo.entries)
                self._set.send_best_effort(functools.partial(self._set.network.send_message, pdo.cob, payload))

    def _send_event_tpdos(self, now: float) -> None:
        """Event-driven TPDOs (types 254/255): on a change of their data, not within the inhibit time."""
        if self.tpdo_frozen or self.nmt_state != "OPERATIONAL":
            return
        for pdo in self._tpdos:
            if pdo.trans < 254 or now - pdo.last_t < pdo.inhibit_s:
                continue
            payload = b"".join(self.node.get_data(i, s) for i, s, _ in pdo.entries)
            if payload != pdo.last:
                pdo.last, pdo.last_t = payload, now
                self._set.send_best_effort(functools.partial(self._set.network.send_message, pdo.cob, payload))

    def _emcy(self, code: int, register: int) -> None:
        """Log and send an EMCY; a bus that cannot take it does not stop the caller (a real drive
        performs its fault reaction whether or not the EMCY reaches anyone)."""
        self.emcy_log.append((time.monotonic(), code))
        self._set.send_best_effort(functools.partial(self.node.emcy.send, code, register))

    # ------------------------------------------------------------------ faults and physics
    def fault(self, code: int, register: int = 0x01, *, persistent: bool = False) -> None:
        """Enter the fault reaction for EMCY ``code`` (set lock held); an unpowered drive has none."""
        if not self.powered:
            return
        self._record_error(code, register)
        self._persistent_fault = persistent
        if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            self.state = State.FAULT_REACTION_ACTIVE
        else:
            self.state = State.FAULT
        self._emcy(code, register)  # after the state change: the reaction never depends on the bus

    def _record_error(self, code: int, register: int) -> None:
        self.error_code, self.error_register = code, register
        self.error_history.insert(0, code)
        del self.error_history[_HISTORY:]

    def _host_lost(self) -> None:
        """The consumer heartbeat timed out: EMCY 0x8130, then the reaction stored in 0x6007."""
        option = self._get(od.ABORT_CONNECTION_OPTION)
        code, register = od.EMCY_HEARTBEAT, _EMCY_REGISTER_COMMUNICATION
        if option == od.ABORT_CONNECTION_FAULT:
            self.fault(code, register)
            return
        self._record_error(code, register)
        if option == 2 and self.state in (
            State.OPERATION_ENABLED,
            State.QUICK_STOP_ACTIVE,
            State.SWITCHED_ON,
            State.READY_TO_SWITCH_ON,
        ):
            self.state = State.SWITCH_ON_DISABLED  # "disable voltage": the power stage goes off
        elif option == 3 and self.state is State.OPERATION_ENABLED:
            self.state = State.QUICK_STOP_ACTIVE
        self._emcy(code, register)  # option 0: reported, nothing else (the motor keeps turning)

    def step(self, now: float, dt: float) -> None:
        """Advance the profile generator, the heartbeat consumer and the event TPDOs by ``dt`` (lock held)."""
        if not self.powered:
            return
        if self._hb_armed and now - self._hb_last > self._consumer_s:
            self._hb_armed = False
            self.heartbeat_fault_latency_s = now - self._hb_last
            self._host_lost()
        s = self.state
        if s is State.OPERATION_ENABLED and self.mode == od.MODE_PROFILE_VELOCITY:
            target = 0 if self.controlword & 0x100 else self.target_rpm
            target = max(-self.vmax, min(self.vmax, target))
            d = self.demand_rpm
            accelerating = abs(target) > abs(d) and (d == 0 or (target > 0) == (d > 0))
            self._ramp(target, self.acc if accelerating else self.dec, dt)
        elif s is State.OPERATION_ENABLED and self.mode == od.MODE_HOMING:
            speed = self.homing.step(self.raw_qc, standing=abs(self.demand_rpm) < 1e-9)
            self._ramp(max(-self.vmax, min(self.vmax, speed)), self._get(od.HOMING_ACCELERATION), dt)
        elif s is State.QUICK_STOP_ACTIVE:
            self.homing.interrupt()
            self._ramp(0.0, self.qs_dec, dt)
        elif s is State.FAULT_REACTION_ACTIVE:
            reaction = self._get(od.FAULT_REACTION_OPTION)
            if reaction == 0:
                self.demand_rpm = 0.0  # disable drive function: no ramp
            else:
                self._ramp(0.0, self.dec if reaction == 1 else self.qs_dec, dt)
            if self.demand_rpm == 0.0:
                self.state = State.FAULT
        elif s is not State.OPERATION_ENABLED:
            self.demand_rpm = 0.0
        if self._tpdos:
            self._send_event_tpdos(now)

    def _ramp(self, target: float, rate: float, dt: float) -> None:
        step = rate * dt
        d = self.demand_rpm
        self.demand_rpm = min(d + step, target) if target > d else max(d - step, target)

    def feed(self, dt: float, q_rad: float, qd_rad_s: float, current_a: float) -> None:
        """Take the plant's joint values and update the reported motor quantities."""
        g = self.cfg.gear_ratio
        self.raw_qc = q_rad * g / (2 * math.pi) * _QC_PER_REV * self.cfg.encoder_lines
        self.position_qc = self.raw_qc + self.homing.shift_qc
        self.velocity_rpm = qd_rad_s * g * 60.0 / (2 * math.pi)
        self.current_ma = current_a * 1000.0
        a = dt / (_FILTER_TAU_S + dt) if dt > 0 else 0.0
        self.velocity_avg_rpm += a * (self.velocity_rpm - self.velocity_avg_rpm)
        self.current_avg_ma += a * (self.current_ma - self.current_avg_ma)
