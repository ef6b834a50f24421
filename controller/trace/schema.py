"""The one trace schema: the columns of every per-tick trace, with units and meaning.

The service (``ebplan run``), the closed-loop scenarios (``ebplan sim``), co-simulation and the
plots all write or read these names, so a robot trace and a simulated trace of the same path
line up column for column. Joints and path components are numbered from 1, as in the thesis
(``q1 … q4`` for Tetis).

Columns, in order:

- the core columns (:data:`CORE`), always;
- per joint ``i = 1..n`` (:data:`JOINT`): measured position and velocity, their setpoints, the
  command (``u`` for velocity-mode drives and kinematic control, ``tau`` for torque control: the
  one a producer does not command is NaN) and the motor current;
- per task-space component ``i = 1..m`` (:data:`TASK`), only when the producer knows the task map:
  the measured task coordinate and its reference (Tetis: x, y, z [mm] and the pitch [rad]).

A value a producer cannot measure is NaN (``nan`` in CSV), never a guess.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Column:
    """One column: ``name`` (a template with ``{i}`` for per-joint/per-component columns)."""

    name: str
    unit: str
    meaning: str

    def named(self, i: int) -> str:
        """The column's name for joint or component ``i`` (1-based)."""
        return self.name.format(i=i)


#: Every trace has these, in this order.
CORE: tuple[Column, ...] = (
    Column("t", "s", "time since the path started"),
    Column("s", "1", "path parameter of the tick's setpoint, in [0, 1]"),
    Column("sd", "1/s", "ṡ of the setpoint"),
    Column("sdd", "1/s²", "s̈ of the setpoint"),
    Column("v", "1", "the planner's decision variable (input of the lifted system, thesis timing)"),
    Column("budget", "planner unit", "remaining budget handed to the planner this tick"),
    Column("energy_error", "planner unit", "e = J − budget of the last prediction (J: predicted energy)"),
    Column("status", "1", "planner StepStatus code of the tick (≥ 0 ok, < 0 error)"),
    Column("flags", "1", "planner StepFlags bits of the tick"),
    Column("energy_tick", "planner unit", "the planner's own model energy of the tick"),
    Column("meter_tick", "planner unit", "the budget meter's reading of the tick, in planner units"),
    Column("meter_used", "meter unit", "the meter's cumulative reading in its own unit (A·rad, J, …)"),
    Column("tracking_error", "path unit", "max over the path components of |reference − measured|"),
)

#: Per joint ``i`` (1-based).
JOINT: tuple[Column, ...] = (
    Column("q{i}", "rad", "measured joint position"),
    Column("q{i}_d", "rad", "joint position setpoint"),
    Column("qd{i}", "rad/s", "measured joint velocity"),
    Column("qd{i}_d", "rad/s", "joint velocity setpoint (feed-forward)"),
    Column("u{i}", "rad/s", "joint velocity command (velocity-mode drives, kinematic control)"),
    Column("tau{i}", "N·m", "joint torque command (computed-torque control)"),
    Column("i{i}", "A", "motor current"),
)

#: Per task-space component ``i`` (1-based), when the producer knows the task map.
TASK: tuple[Column, ...] = (
    Column("x{i}", "task unit", "measured task coordinate (forward kinematics of the joints)"),
    Column("x{i}_d", "task unit", "task coordinate of the reference"),
)


class SchemaError(ValueError):
    """A trace whose columns are not the schema's (the message names the first difference)."""


@dataclass(frozen=True)
class TraceSchema:
    """The column layout of a trace with ``joints`` joints and ``task`` task components."""

    joints: int
    task: int = 0

    @property
    def columns(self) -> list[str]:
        """All column names, in order."""
        names = [c.name for c in CORE]
        names += [c.named(i) for i in range(1, self.joints + 1) for c in JOINT]
        names += [c.named(i) for i in range(1, self.task + 1) for c in TASK]
        return names

    def index(self, name: str) -> int:
        """Column index of ``name``; KeyError naming it otherwise."""
        try:
            return self.columns.index(name)
        except ValueError:
            raise KeyError(f"trace column {name!r} is not in the schema") from None

    def joint_index(self, template: str, i: int) -> int:
        """Index of the per-joint column ``template`` (e.g. ``"q{i}_d"``) for 0-based joint ``i``."""
        return self.index(template.format(i=i + 1))

    def labels(self, joint_names: Sequence[str] | None = None) -> dict[str, str]:
        """Every column's label with its unit, the joints named as the robot model names them (the
        column names stay ``q1 …`` for the readers that select by name): ``q1`` → ``joint1:
        measured joint position [rad]``; without names (or the wrong number) ``joint 1: …``."""
        names = list(joint_names) if joint_names is not None and len(joint_names) == self.joints else None
        out = {c.name: f"{c.meaning} [{c.unit}]" for c in CORE}
        for i in range(1, self.joints + 1):
            who = names[i - 1] if names else f"joint {i}"
            out.update({c.named(i): f"{who}: {c.meaning} [{c.unit}]" for c in JOINT})
        out.update({c.named(i): f"task {i}: {c.meaning} [{c.unit}]" for i in range(1, self.task + 1) for c in TASK})
        return out

    def units(self) -> dict[str, str]:
        """Unit of every column."""
        out = {c.name: c.unit for c in CORE}
        out.update({c.named(i): c.unit for i in range(1, self.joints + 1) for c in JOINT})
        out.update({c.named(i): c.unit for i in range(1, self.task + 1) for c in TASK})
        return out

    @classmethod
    def of(cls, columns: Sequence[str]) -> TraceSchema:
        """The schema these columns follow; :class:`SchemaError` if they follow none."""
        joints = sum(1 for c in columns if c.startswith("q") and c[1:].isdigit())
        task = sum(1 for c in columns if c.startswith("x") and c[1:].isdigit())
        schema = cls(joints, task)
        expected = schema.columns
        if list(columns) != expected:
            for k, (got, want) in enumerate(zip(columns, expected, strict=False)):
                if got != want:
                    raise SchemaError(f"trace column {k + 1} is {got!r}, the schema has {want!r}")
            raise SchemaError(f"trace has {len(columns)} columns, the schema {len(expected)}")
        return schema


def reference_table() -> str:
    """The schema as a Markdown table (docs/service.md holds it; a ``|`` in a meaning escaped)."""
    lines = ["| column | unit | meaning |", "|---|---|---|"]
    for c in (*CORE, *JOINT, *TASK):
        meaning = c.meaning.replace("|", "\\|")
        lines.append(f"| `{c.name}` | {c.unit} | {meaning} |")
    return "\n".join(lines)
