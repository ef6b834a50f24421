"""Simulated EPOS2 drives sharing one bus, one physics thread and one plant (:class:`SimEpos2Set`).

NMT and SYNC frames are dispatched to every drive of the set; physics runs in one thread every
``step_s``: each drive's profile generator and heartbeat consumer advance, a plant
(:mod:`sim.devices.plant`) turns the velocity demands into joint positions, velocities and
currents (a plant with ``limit_current(current_a)`` is first given the drives' output current
limits 0x6410:02), and each drive reports them (:mod:`sim.devices.epos2.device`). Malformed frames (wrong
PDO length) are ignored and counted. Fault injection: any EMCY code
(:meth:`SimEpos2Set.inject_fault`), frozen or silenced feedback
(:meth:`SimEpos2Set.freeze_feedback`), a power cycle (:meth:`SimEpos2Set.power_off`,
:meth:`SimEpos2Set.power_on`); the fault reaction does not depend on the EMCY going out
(see :attr:`SimEpos2Set.bus_error`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence

import can
import canopen
import numpy as np

from drivers import od
from sim.devices.epos2.device import SimAxisConfig, SimEpos2
from sim.devices.plant import FirstOrderVelocityPlant, PlantCallback


class SimEpos2Set:
    """Simulated EPOS2 drives sharing one bus, one physics thread and one plant.

    :param bus: an open python-can bus (this object takes ownership).
    :param axes: the simulated axes.
    :param step_s: physics period of the simulation thread.
    :param plant: see :mod:`sim.devices.plant`; default a :class:`FirstOrderVelocityPlant`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        axes: Sequence[SimAxisConfig],
        *,
        step_s: float = 0.002,
        plant: PlantCallback | None = None,
    ) -> None:
        self.lock = threading.RLock()
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05
        self.network.NOTIFIER_SHUTDOWN_TIMEOUT = 0.5
        self.drives = [SimEpos2(self, a) for a in axes]
        self._by_id = {d.node_id: d for d in self.drives}
        for d in self.drives:
            self.network.add_node(d.node)
            # LocalNode's NmtSlave only sets a state number; we handle NMT ourselves.
            self.network.unsubscribe(0, d.node.nmt.on_command)
        self.network.subscribe(od.NMT_COB, self._on_nmt)
        self.network.subscribe(od.SYNC_COB, self._on_sync)
        self.step_s = step_s
        self._plant: PlantCallback = plant or FirstOrderVelocityPlant([a.gear_ratio for a in axes])
        self._demand = np.zeros(len(axes))
        self._current_limit = np.zeros(len(axes))  # the drives' 0x6410:02 [A], for a plant that saturates
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.errors: list[BaseException] = []  #: exceptions caught in the physics thread
        self.send_failures = 0  #: frames (EMCY, TPDO) the bus would not take
        self._send_error: str | None = None  # the first of them

    def send_best_effort(self, send: Callable[[], object]) -> None:
        """Call ``send``; a bus that is gone (socket closed or reset, receive thread stopped) is
        counted and remembered instead of raised."""
        try:
            send()
        except (can.CanError, OSError, RuntimeError) as exc:
            self.send_failures += 1
            if self._send_error is None:
                self._send_error = f"{type(exc).__name__}: {str(exc).split('  Traceback')[0].strip()}"

    @property
    def bus_error(self) -> str | None:
        """Why this set's bus is gone: the receive thread's error, else the first failed send."""
        notifier = self.network.notifier
        exc = notifier.exception if notifier is not None else None
        if exc is not None:
            return f"receive: {type(exc).__name__}: {str(exc).split('  Traceback')[0].strip()}"
        return self._send_error

    def set_plant(self, plant: PlantCallback) -> None:
        """Couple a plant: ``plant(dt_s, motor_rpm) -> (q_rad, qd_rad_s, current_a)``."""
        with self.lock:
            self._plant = plant

    def drive(self, node_id: int) -> SimEpos2:
        """The simulated drive with ``node_id``."""
        return self._by_id[node_id]

    def start(self) -> None:
        """Connect, power up every drive (boot-up, PRE-OPERATIONAL) and start the physics."""
        self.network.connect()
        with self.lock:
            for d in self.drives:
                d.reset(application=True)
        self._thread = threading.Thread(target=self._run, name="sim-epos2", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the physics thread and the heartbeats, and release the bus."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for d in self.drives:
            d.node.nmt.stop_heartbeat()
        self.network.disconnect()

    def __enter__(self) -> SimEpos2Set:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def inject_fault(self, node_id: int, code: int, register: int = 0x01, *, persistent: bool = False) -> None:
        """Make drive ``node_id`` send EMCY ``code`` and enter its fault reaction.

        ``persistent`` faults survive fault resets (the cause is still present).
        """
        with self.lock:
            self._by_id[node_id].fault(code, register, persistent=persistent)

    def report(self) -> dict[str, object]:
        """A snapshot of every drive (for tests in another process: ``--report FILE``)."""
        with self.lock:
            q = getattr(self._plant, "q", None)  # a robot plant: where its joints really are [rad]
            return {
                "t": time.monotonic(),
                "errors": len(self.errors),
                "bus_error": self.bus_error,
                "joint_q": None if q is None else [float(x) for x in q],
                "send_failures": self.send_failures,
                "drives": [
                    {
                        "node_id": d.node_id,
                        "state": d.state.name,
                        "nmt": d.nmt_state,
                        "powered": d.powered,
                        "error_code": d.error_code,
                        "demand_rpm": d.demand_rpm,
                        "velocity_rpm": d.velocity_rpm,
                        "emcy": [c for _, c in d.emcy_log],
                        "heartbeat_fault_latency_s": d.heartbeat_fault_latency_s,
                        "malformed_frames": d.malformed_frames,
                        "abort_connection_option": d.setting(od.ABORT_CONNECTION_OPTION),
                        "fault_reaction_option": d.setting(od.FAULT_REACTION_OPTION),
                    }
                    for d in self.drives
                ],
            }

    def freeze_feedback(self, node_id: int, *, heartbeat_too: bool = False) -> None:
        """Drive ``node_id`` stops sending TPDOs (and, with ``heartbeat_too``, its heartbeat);
        it still obeys the RPDOs it receives."""
        with self.lock:
            d = self._by_id[node_id]
            d.tpdo_frozen = True
            if heartbeat_too:
                d.node.nmt.stop_heartbeat()

    def power_off(self, node_id: int) -> None:
        """Cut drive ``node_id``'s supply: silent (no heartbeat, TPDO, EMCY, SDO answer), deaf to
        NMT/SYNC/RPDOs, its motor coasting (:meth:`SimEpos2.power_off`)."""
        with self.lock:
            self._by_id[node_id].power_off()

    def power_on(self, node_id: int) -> None:
        """Power drive ``node_id`` up again: boot-up, PRE-OPERATIONAL, SWITCH ON DISABLED, what the
        host wrote since the last store forgotten (:meth:`SimEpos2.power_on`)."""
        with self.lock:
            self._by_id[node_id].power_on()

    def clear_fault_cause(self, node_id: int) -> None:
        """Remove the cause of a persistent injected fault so a fault reset succeeds."""
        with self.lock:
            self._by_id[node_id]._persistent_fault = False

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 2:
            return
        cmd, node_id = data[0], data[1]
        with self.lock:
            for d in self.drives:
                if node_id in (0, d.node_id):
                    d.on_nmt(cmd)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            for d in self.drives:
                d.on_sync()

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(self.step_s):
            now = time.monotonic()
            dt = now - last
            last = now
            try:
                with self.lock:
                    for k, d in enumerate(self.drives):
                        d.step(now, dt)
                        self._demand[k] = d.demand_rpm
                        self._current_limit[k] = d.output_current_limit_a
                    limit_current = getattr(self._plant, "limit_current", None)
                    if limit_current is not None:  # a plant that saturates at the drives' current limit
                        limit_current(self._current_limit)
                    q, qd, cur = self._plant(dt, self._demand)
                    for k, d in enumerate(self.drives):
                        d.feed(dt, float(q[k]), float(qd[k]), float(cur[k]))
            except Exception as exc:  # recorded for the tests, never kills the thread
                self.errors.append(exc)
