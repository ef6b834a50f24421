"""The saved Foxglove layout of ebplan (``controller/views/layout.json``, for Tetis's 4 joints).

Import it in Foxglove with *Layouts → Import from file*; it fits the live view (``ebplan view``),
recordings (``ebplan record``) and every run's ``run.mcap``, which share their topics. Panels:
budget and predicted energy, v, joints against their setpoints (one colour per joint; the
setpoint is the lighter line), tracking error, currents, velocity commands, the task path and the arm
(URDF on its TF chain) in 3D,
the status log and the raw status. ``python -m controller.views.layout --joints N`` prints the
layout for an N-joint robot; a test holds the committed file to :func:`build` and checks that
every message path resolves to a number in the channels' schemas.

Format: what the Foxglove app exports and imports, ``{"configById": {"<Panel>!<id>": {...}},
"globalVariables", "userNodes", "playbackConfig", "layout": <mosaic>}``; the Log panel's id is
``RosOut``. JSON messages have no header stamp: the plots use the receive (log) time.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from importlib import resources
from typing import Any

from controller.views import schemas
from controller.views.channels import TOPICS

#: one colour per joint (matplotlib's tab10, as the figures), and a lighter one for its setpoint
COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
LIGHT = ["#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7"]
LAYOUT_FILE = "layout.json"


def _series(value: str, label: str, color: str) -> dict[str, Any]:
    return {"value": value, "label": label, "color": color, "enabled": True, "timestampMethod": "receiveTime"}


def _plot(title: str, paths: list[dict[str, Any]], y_label: str) -> dict[str, Any]:
    return {
        "foxglovePanelTitle": title,
        "lichtblickPanelTitle": title,
        "paths": paths,
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": True,
        "isSynced": True,
        "xAxisVal": "timestamp",
        "followingViewWidth": 30,
        "yAxisLabel": y_label,
    }


def _split(first: Any, second: Any, direction: str, pct: float) -> dict[str, Any]:
    return {"first": first, "second": second, "direction": direction, "splitPercentage": pct}


def build(joints: int = 4) -> dict[str, Any]:
    """The layout for a robot with ``joints`` joints (labels from 1, as the trace)."""
    js = range(joints)
    cfg: dict[str, Any] = {
        "Plot!budget": _plot(
            "Budget and predicted energy",
            [
                _series("/planner.budget", "budget", COLORS[0]),
                _series("/planner.predicted_energy", "predicted energy J", COLORS[1]),
            ],
            "planner unit (J with the dynamic model)",
        ),
        "Plot!v": _plot("v (pace) and s", [_series("/planner.v", "v", COLORS[2])], "v [1]"),
        "Plot!joints": _plot(
            "Joints vs setpoints",
            [
                p
                for i in js
                for p in (
                    _series(f"/joints.q[{i}]", f"q{i + 1}", COLORS[i % 8]),
                    _series(f"/joints.q_ref[{i}]", f"q{i + 1} setpoint", LIGHT[i % 8]),
                )
            ],
            "rad",
        ),
        "Plot!error": _plot(
            "Tracking error q_ref - q", [_series(f"/joints.e[{i}]", f"e{i + 1}", COLORS[i % 8]) for i in js], "rad"
        ),
        "Plot!currents": _plot(
            "Motor currents", [_series(f"/joints.current[{i}]", f"I{i + 1}", COLORS[i % 8]) for i in js], "A"
        ),
        "Plot!commands": _plot(
            "Velocity commands", [_series(f"/joints.command[{i}]", f"u{i + 1}", COLORS[i % 8]) for i in js], "rad/s"
        ),
        "3D!path": {
            "foxglovePanelTitle": "Task path and arm",
            "lichtblickPanelTitle": "Task path and arm",
            "followTf": "world",
            "followMode": "follow-none",
            "scene": {},
            "transforms": {},
            "layers": {},
            "topics": {
                "/task_path": {"visible": True},
                "/ee_pose": {"visible": True, "type": "axis", "axisScale": 0.05},
                "/tf": {"visible": True},
                "/robot_description": {"visible": True},  # the URDF: the arm drawn on /tf's chain
            },
            "cameraState": {
                "distance": 1.5,
                "perspective": True,
                "phi": 60,
                "thetaOffset": 45,
                "target": [0.3, 0, 0.1],
                "targetOffset": [0, 0, 0],
                "targetOrientation": [0, 0, 0, 1],
                "fovy": 45,
                "near": 0.01,
                "far": 100,
            },
        },
        "RosOut!log": {
            "foxglovePanelTitle": "Status log",
            "lichtblickPanelTitle": "Status log",
            "searchTerms": [],
            "minLogLevel": 1,
            "topicToRender": "/log",
        },
        "RawMessages!status": {
            "foxglovePanelTitle": "Status",
            "lichtblickPanelTitle": "Status",
            "topicPath": "/status",
            "diffEnabled": False,
            "diffMethod": "custom",
            "diffTopicPath": "",
            "showFullMessageForDiff": False,
        },
    }
    plots = _split(
        _split(_split("Plot!budget", "Plot!v", "column", 60), "Plot!joints", "column", 50),
        _split("Plot!error", _split("Plot!currents", "Plot!commands", "column", 50), "column", 34),
        "column",
        55,
    )
    right = _split("3D!path", _split("RosOut!log", "RawMessages!status", "column", 60), "column", 55)
    return {
        "configById": cfg,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split(plots, right, "row", 62),
    }


def shipped() -> dict[str, Any]:
    """The committed ``layout.json``."""
    layout: dict[str, Any] = json.loads(
        resources.files("controller.views").joinpath(LAYOUT_FILE).read_text(encoding="utf-8")
    )
    return layout


def _leaves(node: Any) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def field_type(schema: dict[str, Any], fields: list[str]) -> str | None:
    """The type of ``a.b[0].c`` in a JSON Schema (None: no such field)."""
    node = schema
    for f in fields:
        m = re.fullmatch(r"(\w+)(\[\d+\])?", f)
        if not m or node.get("type") != "object" or m.group(1) not in node.get("properties", {}):
            return None
        node = node["properties"][m.group(1)]
        if m.group(2):
            if node.get("type") != "array":
                return None
            node = node["items"]
    kind = node.get("type")
    return kind if isinstance(kind, str) else None


def check(layout: dict[str, Any]) -> list[str]:
    """What in ``layout`` does not fit our channels (empty: everything does)."""
    problems = []
    if sorted(_leaves(layout["layout"])) != sorted(layout["configById"]):
        problems.append("the mosaic's panels are not the configured panels")
    for pid, cfg in layout["configById"].items():
        for p in cfg.get("paths", []):
            topic, _, rest = p["value"].partition(".")
            if topic not in TOPICS:
                problems.append(f"{pid}: unknown topic {topic}")
                continue
            kind = field_type(schemas.schema(TOPICS[topic]), rest.split("."))
            if kind not in ("number", "integer"):
                problems.append(f"{pid}: {p['value']} is {kind!r}, not a number")
        problems += [
            f"{pid}: {key} {cfg[key]} is not a topic"
            for key in ("topicToRender", "topicPath")
            if key in cfg and cfg[key] not in TOPICS
        ]
        problems += [f"{pid}: 3D topic {t} unknown" for t in cfg.get("topics", {}) if t not in TOPICS]
    return problems


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m controller.views.layout", description="print the Foxglove layout")
    ap.add_argument("--joints", type=int, default=4)
    args = ap.parse_args(argv)
    sys.stdout.write(json.dumps(build(args.joints), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
