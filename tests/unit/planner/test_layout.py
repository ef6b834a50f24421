"""One source of truth for the kernel ABI (``layout.py``): the committed generated files, the ctypes
structs, the Python enums and the compiled library all agree with it, and a change made in one
place only fails a check that names the field (or define)."""

from __future__ import annotations

import ctypes
import dataclasses
import math
import shutil
import subprocess
from pathlib import Path
from typing import TypedDict, Unpack

import numpy as np
import pytest

from controller.planner import (
    KernelBuildError,
    LiftedSystem,
    Planner,
    PlannerParams,
    SinusoidPath,
    SinusoidTerm,
    StepFlags,
    StepStatus,
    abigen,
    layout,
    thesis_system,
)
from controller.planner import _binding as binding
from controller.planner.layout import LAYOUT, Field, Layout, LayoutError, Member, Role, Struct, Table


class _FieldChanges(TypedDict, total=False):
    """The members of :class:`Field` a test may change."""

    name: str
    ctype: str
    doc: str
    length: int | str | None
    role: Role
    enum: str | None


def _with_field(lay: Layout, struct: str, field: str, **changes: Unpack[_FieldChanges]) -> Layout:
    """``lay`` with one field of one struct changed (in memory only)."""
    structs = []
    for s in lay.structs:
        if s.name == struct:
            s = dataclasses.replace(
                s, fields=tuple(dataclasses.replace(f, **changes) if f.name == field else f for f in s.fields)
            )
        structs.append(s)
    return dataclasses.replace(lay, structs=tuple(structs))


def _swapped(lay: Layout, struct: str, a: str, b: str) -> Layout:
    structs = []
    for s in lay.structs:
        if s.name == struct:
            fields = list(s.fields)
            i, j = [k for k, f in enumerate(fields) if f.name in (a, b)]
            fields[i], fields[j] = fields[j], fields[i]
            s = dataclasses.replace(s, fields=tuple(fields))
        structs.append(s)
    return dataclasses.replace(lay, structs=tuple(structs))


def _with_member(lay: Layout, group: str, name: str, value: int) -> Layout:
    groups = tuple(
        dataclasses.replace(
            g, members=tuple(dataclasses.replace(m, value=value) if m.name == name else m for m in g.members)
        )
        if g.name == group
        else g
        for g in lay.groups
    )
    return dataclasses.replace(lay, groups=groups)


# ---- the committed files ---------------------------------------------------------------------


def test_committed_generated_files_equal_what_the_layout_generates() -> None:
    drifts = abigen.check()
    assert not drifts, "\n".join(str(d) for d in drifts)


def test_generation_is_deterministic() -> None:
    first = {p: t.render() for p, t in abigen.generated().items()}
    assert first == {p: t.render() for p, t in abigen.generated().items()}
    assert all(
        "do not edit" in body.splitlines()[0] or "do not edit" in body.splitlines()[2] for body in first.values()
    )


def test_drift_a_field_renamed_in_the_layout_only_is_named() -> None:
    lay = _with_field(LAYOUT, "ebp_params", "regen_efficiency", name="regen_eff")
    drifts = {d.path: d for d in abigen.check(lay)}
    assert set(drifts) == {abigen.KERNEL_ABI_H, abigen.PARAMS_KEYS_H, abigen.ABI_DOC}
    header = drifts[abigen.KERNEL_ABI_H]
    assert header.origin == "ebp_params.regen_eff"
    assert "regen_efficiency" in str(header)  # the committed line
    assert "regen_eff;" in str(header)  # the generated one
    assert drifts[abigen.PARAMS_KEYS_H].origin == "ebp_params.regen_eff"


def test_drift_a_define_changed_in_the_layout_only_is_named() -> None:
    lay = _with_member(LAYOUT, "flags", "FROZEN", 0x80)
    (header,) = [d for d in abigen.check(lay) if d.path == abigen.KERNEL_ABI_H]
    assert header.origin == "EBP_FLAG_FROZEN"
    assert "0x80" in str(header)
    assert "0x20" in str(header)


def test_drift_a_hand_edit_of_a_generated_file_is_named(tmp_path: Path) -> None:
    for rel, text in abigen.generated().items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text.render())
    keys = tmp_path / abigen.PARAMS_KEYS_H
    keys.write_text(keys.read_text().replace("(size_t)EBP_DYN_ROWS", "(size_t)6"))  # the FMU read 6 of 8 rows
    (drift,) = abigen.check(root=tmp_path)
    assert drift.path == abigen.PARAMS_KEYS_H
    assert drift.origin == "ebp_params.dyn"
    assert abigen.write(root=tmp_path) == [abigen.PARAMS_KEYS_H]
    assert abigen.check(root=tmp_path) == []


# ---- the compiled library and ctypes ------------------------------------------------------


def test_ctypes_structs_library_and_layout_agree_on_every_offset() -> None:
    lib = binding.library()
    binding.check_abi(lib)  # what library() ran at load, repeated explicitly
    for sid, s in enumerate(LAYOUT.structs):
        cs = binding.STRUCTS[s.name]
        have = binding._library_fields(lib, sid)
        assert have[0] == (s.name, 0, ctypes.sizeof(cs)) == (s.name, 0, LAYOUT.struct_size(s))
        for f, off, (name, lib_off, _) in zip(s.fields, LAYOUT.offsets(s), have[1:], strict=True):
            assert (name, lib_off) == (f.name, getattr(cs, f.name).offset) == (f.name, off)
    assert lib.ebp_version() == layout.KERNEL_VERSION


@pytest.mark.parametrize(
    ("lay", "named"),
    [
        (_with_field(LAYOUT, "ebp_params", "freeze_ticks", ctype="double"), "ebp_params.freeze_ticks"),
        (_with_field(LAYOUT, "ebp_state", "q_safe", length=8), "ebp_state.q_safe"),
        (_swapped(LAYOUT, "ebp_params", "v_min", "v_max"), r"ebp_params\.v_max: field 16 of ebp_params is 'v_min'"),
        (_with_field(LAYOUT, "ebp_prediction", "m", name="horizon"), "ebp_prediction.horizon"),
        (_with_member(LAYOUT, "status", "ERR_NUMERIC", -7), "EBP_ERR_NUMERIC"),
        (dataclasses.replace(LAYOUT, version=layout.KERNEL_VERSION + 1), "kernel version"),
    ],
    ids=["retyped", "resized", "reordered", "renamed", "status", "version"],
)
def test_drift_the_layout_changed_alone_fails_the_library_check_naming_it(lay: Layout, named: str) -> None:
    with pytest.raises(KernelBuildError, match=named):
        binding.check_abi(binding.library(), lay)


@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        ("    int32_t freeze_ticks; ", "    int64_t freeze_ticks; ", "ebp_params.freeze_ticks"),
        ("#define EBP_FLAG_FROZEN 0x20 ", "#define EBP_FLAG_FROZEN 0x80 ", "EBP_FLAG_FROZEN"),
    ],
    ids=["field", "define"],
)
def test_drift_the_c_header_changed_alone_fails_loading_naming_it(
    tmp_path: Path, old: str, new: str, named: str
) -> None:
    for src in binding.SOURCES:
        shutil.copy(src, tmp_path / src.name)
    abi = tmp_path / binding.ABI_HEADER.name
    text = abi.read_text()
    assert text.count(old) == 1
    abi.write_text(text.replace(old, new))
    lib_path = binding.compile_kernel(tmp_path / "stale.so", ("-O0",), source=tmp_path / "kernel.c")
    with pytest.raises(KernelBuildError, match=named):
        binding.load(lib_path)


def test_drift_python_enums_are_held_to_the_layout() -> None:
    status = {k: int(m) for k, m in StepStatus.__members__.items()}
    flags = {k: int(m) for k, m in StepFlags.__members__.items()}
    layout.check_members("StepStatus", status, LAYOUT.group("status"))
    layout.check_members("StepFlags", flags, LAYOUT.group("flags"), extra=("NONE",))
    with pytest.raises(LayoutError, match=r"StepFlags\.FROZEN = 32 but layout.py EBP_FLAG_FROZEN = 128"):
        layout.check_members(
            "StepFlags", flags, _with_member(LAYOUT, "flags", "FROZEN", 0x80).group("flags"), extra=("NONE",)
        )
    with pytest.raises(LayoutError, match=r"StepStatus\.ERR_INVALID_PARAMS is missing"):
        layout.check_members(
            "StepStatus", {k: v for k, v in status.items() if k != "ERR_INVALID_PARAMS"}, LAYOUT.group("status")
        )


# ---- the table itself ---------------------------------------------------------------------


def test_the_layout_refuses_inconsistent_declarations() -> None:
    with pytest.raises(LayoutError, match=r"ebp_params\.mu: a parameter field needs a role"):
        _with_field(LAYOUT, "ebp_params", "mu", role="plain")
    with pytest.raises(LayoutError, match=r"ebp_params\.dyn: shape term 'grid' is not an int32_t key"):
        _with_field(LAYOUT, "ebp_params", "dyn", role=Table("dyn.f64", (layout.Dim("grid"), 8)))
    with pytest.raises(LayoutError, match="not a single bit"):
        _with_member(LAYOUT, "flags", "SECANT", 0x41)
    with pytest.raises(LayoutError, match=r"duplicate params\.txt keys"):
        _with_field(LAYOUT, "ebp_params", "coulomb_velocity", name="v0")
    late = Struct("ebp_late", "refers to a struct declared after it", (Field("x", "ebp_later", "not yet declared"),))
    with pytest.raises(LayoutError, match=r"ebp_late\.x: type 'ebp_later'"):
        dataclasses.replace(LAYOUT, structs=(*LAYOUT.structs, late))


def test_a_new_struct_is_one_edit_of_the_layout() -> None:
    """What the next wave does (e.g. a time-optimal timing mode's workspace): one Struct, and the
    header, the ctypes structure and the self-description follow."""
    ws = Struct(
        "ebp_topt_work",
        "time-optimal timing workspace",
        (
            Field("n", "int32_t", "grid nodes"),
            Field("_pad", "int32_t", "alignment"),
            Field("b", "double", "s-dot squared per node", length="EBP_MAX_DIM"),
            Field("pred", "ebp_prediction", "a nested struct"),
        ),
    )
    lay = dataclasses.replace(LAYOUT, structs=(*LAYOUT.structs, ws))
    header = abigen.kernel_abi_h(lay).render()
    assert "} ebp_topt_work;" in header
    assert "ebp_abi_ebp_topt_work_[]" in header
    cs = binding.ctypes_structs(lay)["ebp_topt_work"]
    assert ctypes.sizeof(cs) == lay.struct_size(ws) == 8 + 8 * 16 + 48
    assert [cs.b.offset, cs.pred.offset] == lay.offsets(ws)[2:]
    timing = layout.Group(
        "timing",
        "EBP_TIMING_",
        "enum",
        "timing mode",
        (Member("RHPC", 0, "thesis", "rhpc"), Member("TIME_OPTIMAL", 1, "minimum time", "time-optimal")),
    )
    lay2 = dataclasses.replace(lay, groups=(*lay.groups, timing))
    assert "#define EBP_TIMING_TIME_OPTIMAL 1" in abigen.kernel_abi_h(lay2).render()


def test_a_struct_of_keys_in_the_parameter_block_becomes_fmu_keys(tmp_path: Path) -> None:
    """The next wave's per-joint limits as a struct of keys held by ebp_params: one Struct and
    one Field; params.txt gets ``topt.qd_max0`` …, the FMU's X-macro assigns ``p->topt.qd_max[k]``."""
    topt = Struct(
        "ebp_topt_params",
        "time-optimal timing settings",
        (
            Field("mode", "int32_t", "0 off", role="key"),
            Field("_pad", "int32_t", "alignment", role="padding"),
            Field("qd_max", "double", "joint speed limits [rad/s]", length="EBP_MAX_DIM", role="key"),
        ),
    )
    at = LAYOUT.structs.index(LAYOUT.params)
    before, structs = LAYOUT.structs[:at], LAYOUT.structs[at + 1 :]  # ebp_params holds structs declared before it
    params = dataclasses.replace(
        LAYOUT.params, fields=(*LAYOUT.params.fields, Field("topt", "ebp_topt_params", "limits", role="key"))
    )
    lay = dataclasses.replace(LAYOUT, structs=(*before, topt, params, *structs))
    keys = [k.key for k in lay.param_keys()]
    assert keys[-17:] == ["topt.mode", *(f"topt.qd_max{k}" for k in range(16))]
    assert ("topt.qd_max", topt.field("qd_max")) in lay.key_fields()
    (tmp_path / "kernel_abi.h").write_text(abigen.kernel_abi_h(lay).render())
    (tmp_path / "ebp_params_keys.h").write_text(abigen.params_keys_h(lay).render())
    (tmp_path / "t.c").write_text(
        '#include <stdio.h>\n#include "kernel_abi.h"\n#include "ebp_params_keys.h"\n'
        "int main(void) {\n    ebp_params p;\n    int k = 0;\n"
        "#define SET(key, member, ctype) p.member = (ctype)(k++);\n"
        "    EBP_PARAMS_KEYS(SET)\n"
        '    printf("%d %g %d", EBP_PARAMS_KEY_COUNT, p.topt.qd_max[3], (int)p.topt.mode);\n    return 0;\n}\n'
    )
    cc = shutil.which("cc") or shutil.which("gcc")
    assert cc is not None
    subprocess.run([cc, "-std=c99", "-O0", str(tmp_path / "t.c"), "-o", str(tmp_path / "t")], check=True)
    out = subprocess.run([str(tmp_path / "t")], check=True, capture_output=True, text=True).stdout
    n = len(keys)
    assert out == f"{n} {n - 13} {n - 17}"
    cs = binding.ctypes_structs(lay)["ebp_params"]
    assert cs.topt.offset == lay.offsets(params)[-1]
    with pytest.raises(LayoutError, match=r"ebp_topt_params\.qd_max: a parameter field needs a role"):
        dataclasses.replace(
            lay,
            structs=(
                *before,
                dataclasses.replace(topt, fields=(*topt.fields[:2], dataclasses.replace(topt.fields[2], role="plain"))),
                params,
                *structs,
            ),
        )


# ---- the planner's public export ------------------------------------------------------------


@pytest.fixture(scope="module")
def small() -> Planner:
    w = 4 * math.pi
    path = SinusoidPath([0.0, 0.5], [SinusoidTerm(0, 1.0, w), SinusoidTerm(1, 0.5, w, kind="cos")])
    lifted = LiftedSystem(*thesis_system(3e-2), 0.01, 4000)
    return Planner(path, lifted, PlannerParams(mu=1.0, energy_sum="integral"), v0=5.0)


def test_kernel_block_exports_every_key_and_table_read_only(small: Planner) -> None:
    block = small.kernel_block()
    assert set(block.params) == {path for path, _ in LAYOUT.key_fields()}  # nested keys by dotted path
    assert "opt.tau_max" in block.params
    assert block.int_param("timing") == 0
    assert set(block.tables) == {f.name for f, _ in LAYOUT.tables()}
    ints = {k: v for k, v in block.params.items() if isinstance(v, int)}
    for name, arr in block.tables.items():
        if arr is None:
            assert LAYOUT.params.field(name).role.optional  # type: ignore[union-attr]
            continue
        assert arr.shape == LAYOUT.table_shape(name, ints)
        assert not arr.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            arr[(0,) * arr.ndim] = 1.0
    assert block.array_param("ad") == tuple(float(x) for x in small.lifted.ad.reshape(-1))
    assert block.int_param("dim") == 2
    assert block.float_param("mu") == 1.0
    assert (block.energy_unit, block.space, block.v) == ("EU", "joint", small.v)
    assert (block.kernel_version, block.kernel_digest) == (layout.KERNEL_VERSION, binding.source_digest())
    with pytest.raises(TypeError):
        block.int_param("mu")


def test_prediction_probe_is_the_kernel_prediction(small: Planner) -> None:
    probe = small.prediction_probe((0.0, 0.0, 0.0))
    probe.predict(7.0)
    ref = small.predict(7.0, (0.0, 0.0, 0.0))
    assert probe.result() == ref
    assert (probe.J, probe.dJ, probe.m) == (ref.J, ref.dJ, ref.m)
    v, pred = small.update(0.5 * ref.J, 7.0)
    assert probe.update(7.0, 0.5 * ref.J) == v
    assert probe.result() == pred


def test_with_params_rebuilds_the_same_planner_with_a_change(small: Planner) -> None:
    again = small.with_params(predict_every=10)
    fresh = Planner(small.path, small.lifted, dataclasses.replace(small.params, predict_every=10), v0=small.v)
    assert again.kernel_block().params == fresh.kernel_block().params
    for _ in range(50):
        assert again.step(40.0) == fresh.step(40.0)
        np.testing.assert_array_equal(again.out.q, fresh.out.q)
        assert again.v == fresh.v
