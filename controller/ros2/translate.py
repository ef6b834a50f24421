"""Telemetry samples → ROS 2 messages (CDR): what the daemon publishes and a rosbag2 records.

One translator for every producer: the daemon's and ``ebplan run``'s telemetry thread (live, over
rmw_zenoh), ``ebplan record --ros2`` (a recording of the telemetry) and a run's own bag (its trace
rows turned into the same samples). It takes the JSON streams' fields (:mod:`controller.telemetry`:
``planner``, ``joints``) and gives, per joints sample:

- ``joint_states`` (``sensor_msgs/msg/JointState``): q, q̇, and effort = k_t · G · i per joint when
  the motor constants are known (else empty);
- ``tf`` (``tf2_msgs/msg/TFMessage``): the URDF's whole link chain at q (:class:`RobotDescription`);
- ``controller_state`` (``control_msgs/msg/JointTrajectoryControllerState``): reference (q_ref,
  q̇_ref), feedback (q, q̇), error (q_ref − q, q̇_ref − q̇), output (the velocity command), the speed
  scaling (below); only while a path runs (samples with setpoints);

and ``robot_description`` (``std_msgs/msg/String``, the URDF) once, latched by the publisher.

Speed scaling. A speed-scaled trajectory controller advances its trajectory by ``f·Δt`` per
period; the energy planner does the same to the path: it re-times it, and a re-timed path takes
longer or shorter than planned. ``speed_scaling_factor`` is the ratio of the duration the run's
first prediction planned to the duration the latest prediction plans, ``T₀ / (t_k + m_k·Δt)``
(``m_k``: the prediction's ticks to the end, the planner stream's ``horizon``, taken at the
sample where a new prediction arrived): 1 while the plan holds, 0.8 after a budget cut stretched
the rest of the path by 25 %, above 1 after a raise. It is NaN until the first prediction (a run's
trace holds no horizon: its bag has NaN throughout), and a new run (the run time going back)
starts again from its own first prediction — the first *change* of the horizon, since a run's
first ticks still carry the previous run's last one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from controller.ros2 import messages
from controller.ros2.robot import RobotDescription

JOINT_STATES, TF, ROBOT_DESCRIPTION, CONTROLLER_STATE = "joint_states", "tf", "robot_description", "controller_state"
#: the topics' roles and their message types, in the order they are declared
ROLES: dict[str, str] = {
    JOINT_STATES: messages.JOINT_STATE,
    TF: messages.TF_MESSAGE,
    ROBOT_DESCRIPTION: messages.STRING,
    CONTROLLER_STATE: messages.JTC_STATE,
}


def _floats(values: Any, n: int) -> list[float] | None:
    """``n`` floats (a missing value is NaN, as ROS writes an unknown), or None if not a list of n."""
    if not isinstance(values, list | tuple) or len(values) != n:
        return None
    return [float(v) if isinstance(v, int | float) else math.nan for v in values]


def _minus(a: list[float], b: list[float]) -> list[float]:
    return [x - y for x, y in zip(a, b, strict=True)]


@dataclass
class SpeedScaling:
    """The speed scaling factor of the module docstring, followed from the planner samples."""

    dt_s: float
    factor: float = math.nan
    _planned0: float | None = None
    _horizon: Any = None
    _t: float = -math.inf

    def planner(self, fields: Mapping[str, Any]) -> None:
        t, m = fields.get("t"), fields.get("horizon")
        if not isinstance(t, int | float) or not math.isfinite(t):
            return
        if t < self._t - 1e-9 or self._t == -math.inf:  # a new run (or the first sample seen)
            self._planned0, self.factor = None, math.nan
            # a run's first ticks still carry the previous run's last prediction (the daemon's
            # planner keeps it until its first re-plan): only a change is this run's
            self._horizon = m if t <= 2.0 * self.dt_s else None
        self._t = float(t)
        if not isinstance(m, int | float) or m <= 0 or m == self._horizon:
            return
        self._horizon = m
        planned = float(t) + float(m) * self.dt_s
        if self._planned0 is None:
            self._planned0 = planned
        self.factor = self._planned0 / planned if planned > 0 else 1.0


class Ros2Translator:
    """Telemetry fields → (role, CDR payload) of the module table.

    Args:
        description: the robot's URDF, joint names and TF chain.
        dt_s: the control period (``lifted.dt_s``) the planner's horizon counts in [s].
        effort_nm_per_a: per joint, joint torque per motor current (k_t · gear ratio) [N·m/A];
            None: effort left empty (the drives measure current, not torque).
    """

    def __init__(
        self, description: RobotDescription, dt_s: float, effort_nm_per_a: Sequence[float] | None = None
    ) -> None:
        self.description = description
        self.names = list(description.joint_names)
        self.n = len(self.names)
        if effort_nm_per_a is not None and len(effort_nm_per_a) != self.n:
            raise ValueError(f"effort_nm_per_a: {len(effort_nm_per_a)} entries for {self.n} joints")
        self.effort_nm_per_a = None if effort_nm_per_a is None else [float(x) for x in effort_nm_per_a]
        self.scaling = SpeedScaling(dt_s)

    def robot_description(self) -> bytes:
        return messages.string(self.description.urdf)

    def sample(self, stream: str, fields: Mapping[str, Any], ns: int) -> list[tuple[str, bytes]]:
        """The messages of one telemetry sample, stamped ``ns`` [ns since the epoch]."""
        if stream == "planner":
            self.scaling.planner(fields)
            return []
        if stream != "joints":
            return []
        n = self.n
        q = _floats(fields.get("q"), n)
        if q is None:
            return []
        qd = _floats(fields.get("qd"), n) or []
        out = [(JOINT_STATES, messages.joint_state(ns, self.names, q, qd, self._effort(fields.get("current"))))]
        transforms = self.description.transforms(q)
        if transforms is not None:
            out.append((TF, messages.tf_message(ns, transforms)))
        q_ref, qd_ref = _floats(fields.get("q_ref"), n), _floats(fields.get("qd_ref"), n)
        if q_ref is not None and qd_ref is not None and qd:
            command = _floats(fields.get("command"), n) or []
            out.append(
                (
                    CONTROLLER_STATE,
                    messages.jtc_state(
                        ns,
                        self.names,
                        (q_ref, qd_ref),
                        (q, qd),
                        (_minus(q_ref, q), _minus(qd_ref, qd)),
                        command,
                        self.scaling.factor,
                    ),
                )
            )
        return out

    def _effort(self, current: Any) -> list[float]:
        if self.effort_nm_per_a is None:
            return []
        i = _floats(current, self.n)
        if i is None:
            return []
        return [c * x for c, x in zip(self.effort_nm_per_a, i, strict=True)]


def effort_scale(cfg: Any) -> list[float] | None:
    """Joint torque per motor current [N·m/A] of a service config, where it knows k_t: the copper
    model's motor constants (``planner.energy.copper``), else the embedded simulation's
    (``sim.kt_nm_per_a`` × ``drives.axes[].gear_ratio``); None otherwise."""
    copper = cfg.planner.energy.copper
    if copper is not None:
        return [k * g for k, g in zip(copper.torque_constant_nm_per_a, copper.gear_ratio, strict=True)]
    if cfg.sim.enabled and len(cfg.sim.kt_nm_per_a) == len(cfg.drives.axes):
        return [k * a.gear_ratio for k, a in zip(cfg.sim.kt_nm_per_a, cfg.drives.axes, strict=True)]
    return None
