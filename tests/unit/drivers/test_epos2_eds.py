"""The driver's object table, its start-up plan and the configuration against the EPOS2's device
description (``drivers/epos2/epos2.eds`` + ``models.toml``), and the generated objects doc."""

from __future__ import annotations

import struct
import typing
from pathlib import Path

import canopen
import pytest
from canopen import objectdictionary as cod

from drivers import od
from drivers.epos2 import eds_table
from drivers.epos2.config import AxisConfig, Epos2Config, HomingConfig
from drivers.epos2.eds import eds_path, entries, load_od
from drivers.epos2.models import (
    HOMING_METHODS,
    MODEL_SUBINDEX_FIELDS,
    MODELS,
    TEMPLATE_MODEL,
    VALUE_SET_OBJECTS,
    VALUE_SETS,
)
from drivers.epos2.setup import Check, Log, Write, startup_plan

ROOT = Path(__file__).resolve().parents[3]
_TYPE_OF_FMT = {
    "b": cod.INTEGER8,
    "B": cod.UNSIGNED8,
    "h": cod.INTEGER16,
    "H": cod.UNSIGNED16,
    "i": cod.INTEGER32,
    "I": cod.UNSIGNED32,
}
DRIVER_ENTRIES = [v for v in vars(od).values() if isinstance(v, od.Entry)]


def _var(d: cod.ObjectDictionary, e: od.Entry) -> cod.ODVariable:
    assert e.index in d, f"{e}: not in epos2.eds (an EPOS2 has no such object)"
    obj = d[e.index]
    if isinstance(obj, cod.ODVariable):
        assert e.subindex == 0, f"{e}: 0x{e.index:04X} is a VAR"
        return obj
    assert e.subindex in obj.subindices, f"{e}: no sub-index {e.subindex} in epos2.eds"
    return obj[e.subindex]


@pytest.mark.parametrize("entry", DRIVER_ENTRIES, ids=str)
def test_every_driver_entry_is_in_the_eds_with_its_type(entry: od.Entry) -> None:
    var = _var(load_od(1), entry)
    assert var.data_type == _TYPE_OF_FMT[entry.fmt], f"{entry}: driver {entry.fmt!r}, EDS 0x{var.data_type:X}"
    assert len(var) == entry.bits


def test_pdo_contents_are_mappable_in_their_direction() -> None:
    d = load_od(1)
    for content, receive in ((od.RPDO1_CONTENT, True), (od.TPDO1_CONTENT, False), (od.TPDO2_CONTENT, False)):
        assert sum(e.bits for e in content) <= 64
        for e in content:
            var = _var(d, e)
            assert var.pdo_mappable, e
            assert var.writable if receive else var.readable, e


def _plans() -> list[tuple[str, AxisConfig]]:
    out = [("defaults", AxisConfig(node_id=1, gear_ratio=100.0))]
    for m in MODELS.values():  # every model at the top of its motor-limit ranges
        kw = {f: m.limit(f).high for f in MODEL_SUBINDEX_FIELDS.values()}
        out.append((m.name, AxisConfig(node_id=1, gear_ratio=100.0, model=m.name, **kw)))
    return out


@pytest.mark.parametrize(("name", "axis"), _plans(), ids=[n for n, _ in _plans()])
def test_every_start_up_transfer_is_valid_per_the_eds(name: str, axis: AxisConfig) -> None:
    """Sizes, access, ranges and value sets of every write; reads of readable objects only."""
    model = axis.model if MODELS[axis.model].product_code else TEMPLATE_MODEL
    d = load_od(axis.node_id, model)
    for step in startup_plan(axis, Epos2Config(axes=(axis,))):
        var = _var(d, step.entry)
        assert len(var) == step.entry.bits, step
        if isinstance(step, Write):
            assert var.writable, step
            value = step.value
            assert var.min is None or value >= var.min, step
            assert var.max is None or value <= var.max, step
            allowed = VALUE_SET_OBJECTS.get((step.entry.index, step.entry.subindex))
            assert allowed is None or value in VALUE_SETS[allowed], step
            struct.pack("<" + step.entry.fmt, value)  # fits the type
        else:
            assert isinstance(step, Check | Log)
            assert var.readable, step


def test_every_eds_entry_has_a_default_and_resolves() -> None:
    """canopen's LocalNode answers 0x060A0023 for an entry without a value (no EPOS2 sends it)."""
    for m in (m for m in MODELS.values() if m.product_code):
        for var in entries(load_od(5, m.name)):
            assert var.default is not None, f"0x{var.index:04X}:{var.subindex:02X} {var.name}"


def test_the_template_eds_is_the_70_10_row_of_models_toml() -> None:
    raw = cod.import_od(str(eds_path()), 1)  # without the model overrides
    m = MODELS[TEMPLATE_MODEL]
    motor = raw[0x6410]
    assert isinstance(motor, cod.ODRecord)
    for sub, field in MODEL_SUBINDEX_FIELDS.items():
        lim = m.limit(field)
        assert (motor[sub].min, motor[sub].max, motor[sub].default) == (lim.low, lim.high, lim.default), field
    identity = raw[0x1018]
    assert isinstance(identity, cod.ODRecord)
    assert identity[2].default == m.product_code == raw.device_information.product_number
    abort_action = canopen.LocalNode(1, load_od(1)).object_dictionary[0x6007]
    assert isinstance(abort_action, cod.ODVariable)
    assert abort_action.default == 0  # no action until written


def test_the_config_offers_exactly_the_supported_models_and_homing_methods() -> None:
    assert set(typing.get_args(AxisConfig.model_fields["model"].annotation)) == set(MODELS)
    assert set(typing.get_args(HomingConfig.model_fields["method"].annotation)) == set(HOMING_METHODS)


def test_identity_check_of_a_model_without_a_known_product_code() -> None:
    plan = startup_plan(
        AxisConfig(node_id=1, gear_ratio=100.0, model="24/2"),
        Epos2Config(axes=(AxisConfig(node_id=1, gear_ratio=100.0, model="24/2"),)),
    )
    product = next(s for s in plan if isinstance(s, Check) and s.entry == od.PRODUCT_CODE)
    assert product.accepts(0x61200000)  # an EPOS2 (Module 36/2 hardware 0x6120)
    assert not product.accepts(0x60500000)  # an EPOS4
    assert "0x60500000, expected 0x00200000 in the bits 0x00f00000" in product.refusal(0x60500000)


def test_the_committed_objects_doc_is_current() -> None:
    doc = ROOT / eds_table.DOC
    assert doc.read_text(encoding="utf-8") == eds_table.render(), (
        "docs/epos2-objects.md is stale: python -m drivers.epos2.eds_table --write"
    )
    assert eds_table.main(["--check", "--path", str(doc)]) == 0
