"""The generated configuration reference: docs/config.md and the JSON Schemas are current, units come
from field names and descriptions, and `ebplan config show` round-trips."""

from __future__ import annotations

import json
import re
import tomllib

import jsonschema
import pytest

from controller.config import ServiceConfig, load_service_config
from controller.config.reference import tables, to_toml, unit_of


def test_the_committed_reference_is_current() -> None:
    from tools.config_reference import stale

    assert stale() == []


@pytest.mark.parametrize(
    ("name", "description", "unit"),
    [
        ("dt_s", "", "s"),
        ("consumer_heartbeat_ms", "", "ms"),
        ("max_joint_velocity_rad_s", "", "rad/s"),
        ("k_per_s", "position gain [1/s]", "1/s"),
        ("kt_nm_per_a", "", "N·m/A"),
        ("initial", "in the source's units", ""),
    ],
)
def test_units_from_names_and_descriptions(name: str, description: str, unit: str) -> None:
    assert unit_of(name, description) == unit


def test_every_key_of_the_service_config_is_listed() -> None:
    keys = {r.key for _, _, rows in tables(ServiceConfig) for r in rows}
    assert {"telemetry.history_s", "lifted.dt_s", "drives.axes[].node_id", "planner.energy.copper"} <= keys
    row = next(r for _, _, rows in tables(ServiceConfig) for r in rows if r.key == "telemetry.history_s")
    assert (row.unit, row.default, row.bounds) == ("s", "`10.0`", "≥ 0.0, ≤ 600.0")


def test_the_effective_config_round_trips_through_toml_and_fits_its_schema() -> None:
    cfg = load_service_config(None, ["planner.v0=31", 'telemetry.listen=["tcp/127.0.0.1:7999"]'])
    data = tomllib.loads(to_toml(cfg.model_dump(mode="json")))
    assert ServiceConfig.model_validate(data) == cfg
    from tools.config_reference import SERVICE_SCHEMA

    schema = json.loads(SERVICE_SCHEMA.read_text())
    jsonschema.validate(json.loads(cfg.model_dump_json()), schema)


def test_every_key_has_a_meaning() -> None:
    """docs/config.md had 168 of 306 rows without meaning text; --check now fails on a field without
    a description, [drives] (the driver's own models) included."""
    from tools.config_reference import UNDESCRIBED_ALLOWED, undescribed

    assert undescribed() == []
    assert UNDESCRIBED_ALLOWED == ()


def test_a_field_without_a_description_fails_the_check() -> None:
    from pydantic import BaseModel, Field

    from tools.config_reference import undescribed

    class Inner(BaseModel):
        x: int = Field(default=1, description="an x")
        y: int = 2

    class Outer(BaseModel):
        inner: Inner = Field(default=Inner(), description="a table")
        drives: Inner = Inner()  # no longer allowed: the table and its key y

    assert sorted(undescribed(((Outer, "example"),))) == [
        "example: drives has no description (give its Field a description=)",
        "example: drives.y has no description (give its Field a description=)",
        "example: inner.y has no description (give its Field a description=)",
    ]


def test_a_bar_in_a_meaning_does_not_split_the_row() -> None:
    """`|q̇| ≤ this` ended the meaning cell of three limits rows."""
    from tools.config_reference import DOC

    rows = [line for line in DOC.read_text().splitlines() if line.startswith("| `")]
    assert len(rows) > 300
    for line in rows:
        assert len(re.split(r"(?<!\\)\|", line)) == 8, line
