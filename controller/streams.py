"""The telemetry streams: one typed record per stream, the one contract of publisher and subscriber.

``ebplan run``, the daemon's runs and its hold/jog/goto cycle build these records; the Zenoh
publisher (:mod:`controller.telemetry`) encodes a record's fields by name as the stream's JSON
payload, and the JSON Schemas of the payloads (:mod:`controller.views.schemas`) list the same
names (a test holds the two together). A record is a :class:`typing.NamedTuple`: building one
costs the one tuple a positional sample cost, and a field added or missing is a ``TypeError`` at
the sender, not a payload a subscriber cannot read.

Fields that default to ``None`` are left out of the payload when they are ``None``: the status
stream's daemon-only fields (the transition it reports, the run and the lease) are not sent by
``ebplan run``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol


class _Vector(Protocol):
    """A joint vector (a numpy array)."""

    def tolist(self) -> list[float]: ...


#: stream index → key below the prefix, payload schema name
PLANNER, JOINTS, STATUS = 0, 1, 2
STREAMS = ("planner", "joints", "status")
SCHEMAS = ("ebplan.planner/v1", "ebplan.joints/v2", "ebplan.status/v1")


class PlannerSample(NamedTuple):
    """``…/planner``: the planner's state at a published control tick (planner energy unit)."""

    t: float  #: run time since the path started [s]
    s: float
    sd: float
    sdd: float
    v: float
    error: float  #: e = J − budget of the last prediction
    budget: float  #: the budget handed to the planner this tick
    predicted_energy: float  #: J of the last prediction
    step_us: float  #: wall time of planner.step() [µs]
    horizon: int  #: horizon length of the last prediction [samples]
    status: int  #: StepStatus code


class JointsSample(NamedTuple):
    """``…/joints``: feedback, setpoint, tracking error and command per joint (lists, joint i + 1 at i)."""

    t: float  #: run time (a run) or time since the daemon started (its own moves) [s]
    q: list[float]  #: measured positions [rad]
    qd: list[float]  #: measured velocities [rad/s]
    current: list[float]  #: motor currents [A]
    command: list[float]  #: joint velocity command [rad/s]
    q_ref: list[float]  #: position setpoints [rad]
    qd_ref: list[float]  #: velocity setpoints (feed-forward) [rad/s]
    e: list[float]  #: q_ref − q [rad]

    @classmethod
    def of(
        cls, t: float, q: _Vector, qd: _Vector, current: _Vector, command: _Vector, q_ref: _Vector, qd_ref: _Vector
    ) -> JointsSample:
        """From the loop's arrays (``.tolist()``: outside the tick's allocation budget), ``e`` computed."""
        qs, refs = q.tolist(), q_ref.tolist()
        return cls(
            t,
            qs,
            qd.tolist(),
            current.tolist(),
            command.tolist(),
            refs,
            qd_ref.tolist(),
            [r - m for r, m in zip(refs, qs, strict=True)],
        )


class StatusSample(NamedTuple):
    """``…/status``: the state, every second and at every change."""

    t: float
    state: str
    faults: list[str]
    overruns: int  #: control periods missed so far
    dropped: int  #: telemetry samples dropped so far
    ticks: int
    message: str
    previous: str | None = None  #: the daemon: the state before this transition
    seq: int | None = None  #: the daemon: transitions so far
    run_id: str | None = None  #: the daemon: the run in progress
    lease: str | None = None  #: the daemon: the lease holder
    mono: float | None = None  #: the daemon: its monotonic clock at the sample [s]


Sample = PlannerSample | JointsSample | StatusSample
RECORDS: tuple[type[Sample], ...] = (PlannerSample, JointsSample, StatusSample)  #: in stream order
#: the record type → its stream index
STREAM_OF: dict[type, int] = {PlannerSample: PLANNER, JointsSample: JOINTS, StatusSample: STATUS}
#: the payload's field names per stream (the records' fields)
FIELDS: tuple[tuple[str, ...], ...] = tuple(r._fields for r in RECORDS)


def payload(sample: Sample) -> dict[str, object]:
    """The sample's JSON payload: its fields by name, a ``None`` that is a default left out."""
    defaults = type(sample)._field_defaults
    return {k: v for k, v in zip(sample._fields, sample, strict=True) if v is not None or k not in defaults}
