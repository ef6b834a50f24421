"""The message schemas of recordings and the live view: ours (``ebplan.*``) and Foxglove's.

Every channel of an MCAP file written by ebplan, and every channel ``ebplan view`` serves, has a
JSON Schema; Foxglove, PlotJuggler and Rerun type the fields from it, and the tests validate every
message against it.

* ``ebplan.*``: the telemetry payloads (:mod:`controller.telemetry`), one schema per stream,
  JSON Schema 2020-12 with an explicit ``$schema``. They stay inside the subset Foxglove's
  JSON-Schema reader understands: root ``object``; one ``type`` string per property (no unions,
  no ``null``); arrays of scalars; no ``$ref``. A value that is not a finite number is *left out*
  of a message (JSON has no NaN, and Foxglove's parser refuses ``null`` where a number is
  declared): an absent field means "not measured", the way the trace's NaN does.
* ``foxglove.*``: Foxglove's own schemas (vendored in ``foxglove/``, MIT, see its NOTICE),
  recognised by name: ``foxglove.Log``, ``foxglove.JointStates``, ``foxglove.SceneUpdate``,
  ``foxglove.PoseInFrame``, ``foxglove.FrameTransforms``.
* ROS 2 types (:data:`ROS2_NAMES`: ``std_msgs/msg/String``, the ``/robot_description`` URDF):
  CDR messages with a ``ros2msg`` schema (:mod:`controller.ros2.messages`), the form Foxglove's
  3D panel takes a URDF from; the channel's messages are built as ``{"data": text}`` and
  :func:`encode_ros2` serialises them.
"""

from __future__ import annotations

import functools
import json
import math
from importlib import resources
from typing import Any

DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _num(desc: str) -> dict[str, Any]:
    return {"type": "number", "description": desc}


def _int(desc: str) -> dict[str, Any]:
    return {"type": "integer", "description": desc}


def _arr(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": {"type": "number"}, "description": desc}


ENERGY = "in the planner's energy unit: J with planner.energy_model = \"dynamic\", else the linearized model's unit"

PLANNER: dict[str, Any] = {
    "$schema": DRAFT,
    "title": "ebplan.planner/v1",
    "description": "The planner's state, one sample per published control tick",
    "type": "object",
    "properties": {
        "t": _num("run time since the path started [s]"),
        "s": _num("path parameter of the tick's setpoint, 0..1"),
        "sd": _num("ds/dt of the setpoint [1/s]"),
        "sdd": _num("d2s/dt2 of the setpoint [1/s^2]"),
        "v": _num("the planner's decision variable v (input of the lifted system, sets the pace)"),
        "error": _num(f"e = J - budget of the last prediction, {ENERGY}"),
        "budget": _num(f"remaining budget handed to the planner this tick, {ENERGY}"),
        "predicted_energy": _num(f"J: predicted energy of the rest of the path, {ENERGY}"),
        "step_us": _num("wall time of planner.step() [us] (telemetry only)"),
        "horizon": _int("horizon length m of the last prediction [samples] (telemetry only)"),
        "status": _int("planner StepStatus code (>= 0 ok, < 0 error)"),
        "energy_tick": _num(f"the planner's model energy of the tick, {ENERGY} (run files only)"),
        "meter_used": _num("the budget meter's cumulative reading in its own unit (run files only)"),
        "tracking_error": _num("max over the joints of |q_ref - q| [rad] (run files only)"),
    },
    "required": ["t"],
    "additionalProperties": False,
}

JOINTS: dict[str, Any] = {
    "$schema": DRAFT,
    "title": "ebplan.joints/v2",
    "description": "Joint feedback, setpoints, tracking error and commands; index i is joint i + 1",
    "type": "object",
    "properties": {
        "t": _num("run time since the path started [s]"),
        "q": _arr("measured joint positions [rad]"),
        "qd": _arr("measured joint velocities [rad/s] (qd is q-dot, not the setpoint)"),
        "current": _arr("motor currents [A]"),
        "command": _arr("joint velocity command u = qd_ref + k (q_ref - q) [rad/s]"),
        "q_ref": _arr("joint position setpoints q_d(s) [rad]"),
        "qd_ref": _arr("joint velocity setpoints (feed-forward) [rad/s]"),
        "e": _arr("tracking error q_ref - q [rad]"),
        "tau": _arr("joint torque command [N m] (computed-torque plants, run files only)"),
    },
    "required": ["t"],
    "additionalProperties": False,
}

STATUS: dict[str, Any] = {
    "$schema": DRAFT,
    "title": "ebplan.status/v1",
    "description": "The service's state, every second and at every change",
    "type": "object",
    "properties": {
        "t": _num("run time [s]"),
        "state": {"type": "string", "description": "running, finished or stopping"},
        "faults": {"type": "array", "items": {"type": "string"}, "description": "active faults"},
        "overruns": _int("control periods missed so far"),
        "dropped": _int("telemetry samples dropped so far (full buffer)"),
        "ticks": _int("control ticks so far"),
        "message": {"type": "string", "description": "why the state changed (empty if nothing to say)"},
        # the daemon's (ebplan serve): the transition it reports, the run in progress, the lease
        # (left out when there is none: no state before the first, no run, no lease)
        "previous": {"type": "string", "description": "the state before this transition (daemon)"},
        "seq": _int("state transitions so far (daemon)"),
        "run_id": {"type": "string", "description": "the run in progress (daemon)"},
        "lease": {"type": "string", "description": "who holds the command lease (daemon)"},
        "mono": _num("the daemon's monotonic clock at the sample [s] (daemon)"),
    },
    "required": ["t", "state"],
    "additionalProperties": False,
}

#: our schemas by name
EBPLAN: dict[str, dict[str, Any]] = {s["title"]: s for s in (PLANNER, JOINTS, STATUS)}

#: Foxglove's schemas this project writes
FOXGLOVE_NAMES = (
    "foxglove.Log",
    "foxglove.JointStates",
    "foxglove.SceneUpdate",
    "foxglove.PoseInFrame",
    "foxglove.FrameTransforms",
)


@functools.cache
def foxglove(name: str) -> dict[str, Any]:
    """A vendored Foxglove JSON Schema by its name (``foxglove.Log``, ...)."""
    if name not in FOXGLOVE_NAMES:
        raise KeyError(f"{name!r} is not one of the vendored Foxglove schemas {FOXGLOVE_NAMES}")
    text = resources.files("controller.views").joinpath("foxglove", f"{name}.json").read_text(encoding="utf-8")
    schema: dict[str, Any] = json.loads(text)
    return schema


def schema(name: str) -> dict[str, Any]:
    """Any JSON Schema this project writes, by name."""
    return EBPLAN[name] if name in EBPLAN else foxglove(name)


#: channels that carry a ROS 2 type, CDR-encoded, instead of JSON
ROS2_NAMES = ("std_msgs/msg/String",)


def ros2_schema(name: str) -> bytes:
    """The ``ros2msg`` schema text of a ROS 2 channel type."""
    from controller.ros2.messages import schema_text

    return schema_text(name).encode()


def encode_ros2(name: str, message: dict[str, Any]) -> bytes:
    """The CDR bytes of a ROS 2 channel's message (``std_msgs/msg/String``: ``{"data": text}``)."""
    from controller.ros2 import messages

    if name != messages.STRING:
        raise ValueError(f"no CDR encoding for {name}")
    return messages.string(str(message["data"]))


def all_schemas() -> dict[str, dict[str, Any]]:
    """Every schema by name."""
    return {**EBPLAN, **{n: foxglove(n) for n in FOXGLOVE_NAMES}}


def encode(message: dict[str, Any]) -> bytes:
    """Strict, compact JSON bytes (ValueError on NaN/inf: build messages with :func:`finite_fields`)."""
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode()


def _finite_scalar(x: object) -> bool:
    if type(x) is float:
        return math.isfinite(x)
    return x is not None


def _finite(x: object) -> bool:
    if type(x) is float:
        return math.isfinite(x)
    if isinstance(x, list | tuple):
        return all(map(_finite_scalar, x)) if all(type(v) is not list for v in x) else all(map(_finite, x))
    return x is not None


def finite_fields(payload: dict[str, Any], allowed: dict[str, Any]) -> dict[str, Any]:
    """``payload`` restricted to the schema's ``properties`` and to fields whose values are all
    finite (a NaN, inf or ``null`` anywhere in a field leaves the field out: "not measured")."""
    return {k: v for k, v in payload.items() if k in allowed and _finite(v)}


def foxglove_problems(schema_: dict[str, Any], where: str = "") -> list[str]:
    """Why Foxglove's JSON-Schema reader would refuse ``schema_`` (empty: it reads it).

    The rules of its parser, re-stated: root ``object`` with ``properties``; each property one
    ``type`` string or a ``oneOf`` of number constants; arrays of scalars or objects, not of arrays.
    """
    if schema_.get("type") != "object":
        return [f"{where or '<root>'}: type {schema_.get('type')!r}, expected 'object'"]
    problems: list[str] = []
    for name, prop in (schema_.get("properties") or {}).items():
        at = f"{where}.{name}" if where else name
        if "$ref" in prop:
            problems.append(f"{at}: $ref")
            continue
        if isinstance(prop.get("oneOf"), list):
            if not all(isinstance(alt.get("const"), int | float) for alt in prop["oneOf"]):
                problems.append(f"{at}: oneOf alternatives must be number constants")
            continue
        kind = prop.get("type")
        if kind in ("boolean", "number", "integer", "string"):
            continue
        if kind == "object":
            problems += foxglove_problems(prop, at)
        elif kind == "array":
            items = prop.get("items") or {}
            if items.get("type") == "object":
                problems += foxglove_problems(items, at + "[]")
            elif items.get("type") not in ("boolean", "number", "integer", "string"):
                problems.append(f"{at}[]: item type {items.get('type')!r}")
        else:
            problems.append(f"{at}: type {kind!r}")
    return problems
