"""A configuration with each kind of bad value is rejected with the field named (exit 2, nothing
started); random TOML into the loader raises ConfigError and nothing else."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.config import ConfigError, load_service_config
from tests.support.processes import CONFIG, ROOT

SHIPPED = ROOT / "controller" / "config" / "demo.toml"


def _axes(*extra: str) -> str:
    """``drives.axes=`` of four axes (node ids 1..4, gear ratio 100); ``extra[k]`` holds TOML fields
    for axis k (a key given there replaces the default one)."""
    tables = []
    for k in range(4):
        fields = {"node_id": str(k + 1), "gear_ratio": "100"}
        text = extra[k] if k < len(extra) else ""
        for item in ([] if not text else [text]) if text.startswith("homing=") else text.split(","):
            if item.strip():
                key, value = item.split("=", 1)
                fields[key.strip()] = value.strip()
        tables.append("{" + ", ".join(f"{key} = {value}" for key, value in fields.items()) + "}")
    return "drives.axes=[" + ", ".join(tables) + "]"


# (override, the field the message must name): every kind of bad value
BAD = [
    ("planner.mu=-1", "planner.mu"),
    ("planner.mu=0", "planner.mu"),
    ("planner.v0=nan", "planner.v0"),
    ("planner.v0=inf", "planner.v0"),
    ("planner.v0=-inf", "planner.v0"),
    ('planner.v0="fast"', "planner.v0"),
    ("planner.v0=[1, 2]", "planner.v0"),
    ('planner.update="sgd"', "planner.update"),
    ("planner.predict_every=0", "planner.predict_every"),
    ("planner.predict_every=1.5", "planner.predict_every"),
    ("planner.unknown_key=1", "planner.unknown_key"),
    ('planner.energy_sum="per-sample"', "planner.energy_sum"),  # the dynamic model needs "integral"
    ("lifted.dt_s=0", "lifted.dt_s"),
    ("lifted.dt_s=-0.02", "lifted.dt_s"),
    ("lifted.dt_s=100", "lifted.dt_s"),
    ("lifted.horizon_max=0", "lifted.horizon_max"),
    ("budget.initial=-1", "budget.initial"),
    ("budget.initial=nan", "budget.initial"),
    ("budget.measured_per_model=0", "budget.measured_per_model"),
    ('budget.source="solar"', "budget.source"),
    ("budget.overspend_tolerance=2", "budget.overspend_tolerance"),
    ("budget.reservoir_timeout_s=0", "budget.reservoir_timeout_s"),
    ('budget.reservoir_unit="volts"', "budget.reservoir_unit"),
    ("control.k_per_s=-4", "control.k_per_s"),
    ("control.max_joint_velocity_rad_s=0", "control.max_joint_velocity_rad_s"),
    ("control.max_joint_velocity_rad_s=inf", "control.max_joint_velocity_rad_s"),
    ("drives.port=0", "drives.port"),
    ("drives.port=70000", "drives.port"),
    ("drives.bitrate=5", "drives.bitrate"),
    ('drives.interface="pcan"', "drives.interface"),
    ("drives.consumer_heartbeat_ms=1", "drives.consumer_heartbeat_ms"),
    ("drives.axes=[]", "drives.axes"),  # at least one axis
    ("drives.axes=[{node_id=1}]", "drives.axes.0.gear_ratio"),  # required: no guessed gear ratio
    (_axes("node_id=0"), "drives.axes.0.node_id"),
    (_axes("node_id=200"), "drives.axes.0.node_id"),
    (_axes("gear_ratio=-100"), "drives.axes.0.gear_ratio"),
    (_axes("max_velocity_rpm=90000"), "drives.axes.0.max_velocity_rpm"),
    # motor limits bounded by the model's 0x6410 ranges (drivers/epos2/models.toml)
    (_axes("", "continuous_current_ma=10001"), "drives.axes.1.continuous_current_ma"),
    (_axes('model="24/5", output_current_ma=10001'), "drives.axes.0.output_current_ma"),
    (_axes("thermal_time_constant_100ms=0"), "drives.axes.0.thermal_time_constant_100ms"),
    (_axes('model="70/5"'), "drives.axes.0.model"),
    (_axes("sensor_type=3"), "drives.axes.0.sensor_type"),
    (_axes("encoder_lines=8"), "drives.axes.0.encoder_lines"),
    (_axes("homing={method=23, speed_switch_rpm=10, speed_zero_rpm=50}"), "drives.axes.0.homing"),
    ("drives.master_listen_s=0.1", "drives: master_listen_s"),  # hears an idle host (100 ms) once at most
    ('path.kind="zigzag"', "path.kind"),
    ("path.grid_n=1", "path.grid_n"),
    ("path.offset=[0.0, 1.0]", "path"),
    ('path.space="polar"', "path.space"),
    ("loops.max_duration_s=0", "loops.max_duration_s"),
    ("loops.ramp_down_s=-1", "loops.ramp_down_s"),
    ("loops.trace_flush_s=0", "loops.trace_flush_s"),
    ("loops.trace_flush_s=-0.5", "loops.trace_flush_s"),
    ("loops.trace_flush_s=nan", "loops.trace_flush_s"),
    ("telemetry.capacity=0", "telemetry.capacity"),
    ("telemetry.decimation=0", "telemetry.decimation"),
    ('telemetry.mode="broker"', "telemetry.mode"),
    ('telemetry.listen="tcp/0.0.0.0:7447"', "telemetry.listen"),  # a string, not a list
    ("sim.payload_kg=-0.2", "sim.payload_kg"),
    ('robot.model="ur5"', "robot.model"),
    ("nonsense.key=1", "nonsense"),
]


@pytest.mark.parametrize(("override", "field"), BAD)
def test_each_kind_of_bad_value_is_rejected_naming_the_field(override: str, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_service_config(SHIPPED, [override])
    assert field in str(err.value), str(err.value)


def test_the_shipped_and_the_e2e_configs_are_valid() -> None:
    load_service_config(SHIPPED)
    load_service_config(CONFIG)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_service_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[planner\nmu = 1")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_service_config(bad)
    bad.write_bytes(b"\xff\xfe[planner]")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_service_config(bad)
    bad.unlink()
    bad.mkdir()  # a directory is not a file
    with pytest.raises(ConfigError):
        load_service_config(bad)
    with pytest.raises(ConfigError, match=r"expected dotted\.key=value"):
        load_service_config(SHIPPED, ["planner.mu"])
    with pytest.raises(ConfigError, match="not a table"):
        load_service_config(SHIPPED, ["planner.newton_step.x=1"])


@pytest.mark.integration
def test_a_bad_config_exits_2_naming_the_field_and_starts_nothing(tmp_path: Path) -> None:
    out_dir = tmp_path / "out"
    t = time.monotonic()
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "run",
            "--config",
            str(SHIPPED),
            "--out",
            str(out_dir),
            "--set",
            "drives.consumer_heartbeat_ms=0",
            "--set",
            "telemetry.listen=[]",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "drives.consumer_heartbeat_ms" in proc.stderr
    assert not out_dir.exists()  # nothing ran, nothing written
    assert "READY" not in proc.stdout + proc.stderr
    assert time.monotonic() - t < 30


# ------------------------------------------------------------------------------ TOML fuzz
_KEYS = st.sampled_from(
    [
        "robot",
        "path",
        "lifted",
        "planner",
        "control",
        "budget",
        "drives",
        "sim",
        "loops",
        "telemetry",
        "mu",
        "v0",
        "dt_s",
        "axes",
        "node_id",
        "kind",
        "x",
    ]
)
_SCALARS = st.one_of(
    st.integers(-(10**20), 10**20), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8), st.booleans()
)
_VALUES = st.recursive(
    _SCALARS,
    lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(_KEYS, inner, max_size=4)),
    max_leaves=12,
)


def _toml_value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.encode("unicode_escape").decode("ascii").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    assert isinstance(v, dict)
    return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    tables=st.dictionaries(_KEYS, st.dictionaries(_KEYS, _VALUES, max_size=5), max_size=6),
    junk=st.one_of(st.just(""), st.text(max_size=30)),
)
def test_random_toml_only_config_errors(tmp_path: Path, tables: dict[str, dict[str, object]], junk: str) -> None:
    text = (
        "".join(
            f"[{t}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in body.items()) for t, body in tables.items()
        )
        + junk
    )
    path = tmp_path / "fuzz.toml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    with contextlib.suppress(ConfigError):
        load_service_config(path)


@settings(max_examples=150, deadline=None)
@given(key=st.lists(_KEYS, min_size=1, max_size=3), value=_VALUES)
def test_random_overrides_only_config_errors(key: list[str], value: object) -> None:
    with contextlib.suppress(ConfigError):
        load_service_config(SHIPPED, [f"{'.'.join(key)}={_toml_value(value)}"])
