"""The configuration loader refuses input that is too large or nested too deep, before the TOML
parser (or the deep copies and the validation after it) recurses: a ConfigError naming the file
or the override and the limit, never a RecursionError (issue 22: a ``reload`` with deeply nested
TOML killed the daemon)."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.config import MAX_CONFIG_BYTES, MAX_NESTING, ConfigError, load_service_config
from controller.config.loading import data_nesting, parse_override, toml_nesting
from sim.scenarios.config import ScenarioError, load_scenario

SHIPPED = Path(__file__).resolve().parents[3] / "controller" / "config" / "demo.toml"
DEEP = 5000  # tomllib's recursion ends near 500 levels


def _with(tmp_path: Path, extra: str, name: str = "deep.toml", base: Path = SHIPPED) -> Path:
    path = tmp_path / name
    path.write_text(base.read_text(encoding="utf-8") + "\n" + extra, encoding="utf-8")
    return path


@pytest.mark.parametrize(
    "extra",
    [
        "[planner.x]\ny = " + "[" * DEEP + "]" * DEEP + "\n",  # arrays
        "[planner.x]\ny = " + "{a = " * DEEP + "1" + "}" * DEEP + "\n",  # inline tables
        "[planner.x]\ny = " + "[{a = " * (DEEP // 2) + "1" + "}]" * (DEEP // 2) + "\n",
    ],
    ids=["arrays", "inline-tables", "mixed"],
)
def test_a_file_nested_too_deep_is_refused_naming_the_file_and_the_limit(tmp_path: Path, extra: str) -> None:
    path = _with(tmp_path, extra)
    with pytest.raises(ConfigError) as err:
        load_service_config(path)
    text = str(err.value)
    assert str(path) in text
    assert f"limit of {MAX_NESTING}" in text


def test_dotted_keys_nested_too_deep_are_refused(tmp_path: Path) -> None:
    """``a.a.a… = 1`` nests without a bracket: tomllib reads it, the copies after it would recurse."""
    path = tmp_path / "dotted.toml"
    path.write_text(SHIPPED.read_text(encoding="utf-8").replace("[robot]", ".".join(["x"] * 20_000) + " = 1\n[robot]"))
    with pytest.raises(ConfigError, match=rf"{path}: tables and arrays nested 20000 deep, beyond the limit of 32"):
        load_service_config(path)


def test_a_file_too_large_is_refused_without_reading_it_whole(tmp_path: Path) -> None:
    path = _with(tmp_path, "# " + "x" * MAX_CONFIG_BYTES + "\n")
    with pytest.raises(ConfigError, match=rf"{path}: longer than the limit of {MAX_CONFIG_BYTES} bytes"):
        load_service_config(path)


@pytest.mark.parametrize(
    ("override", "what"),
    [
        ("planner.x=" + "[" * DEEP + "]" * DEEP, f"nested {DEEP} deep, beyond the limit of {MAX_NESTING}"),
        ("planner.x=" + "{a=" * DEEP + "1" + "}" * DEEP, f"nested {DEEP} deep, beyond the limit of {MAX_NESTING}"),
        (".".join(["x"] * 5000) + "=1", f"a key 5000 tables deep, beyond the limit of {MAX_NESTING}"),
        ("planner.x=" + "{" + ".".join(["a"] * 5000) + "=1}", f"nested 5001 deep, beyond the limit of {MAX_NESTING}"),
        ("planner.x=" + '"' + "y" * MAX_CONFIG_BYTES + '"', f"longer than the limit of {MAX_CONFIG_BYTES} bytes"),
    ],
    ids=["arrays", "inline-tables", "dotted-key", "dotted-inline", "long"],
)
def test_a_set_override_too_deep_or_too_long_is_refused(override: str, what: str) -> None:
    with pytest.raises(ConfigError, match="override") as err:
        load_service_config(SHIPPED, [override])
    assert what in str(err.value)
    assert len(str(err.value)) < 400  # the message quotes an excerpt, not the 5000 levels


def test_overrides_that_nest_deep_together_are_refused() -> None:
    """Each override within the limit, the key's depth plus the value's beyond it."""
    key = ".".join(["planner", *["x"] * 20])
    value = "[" * 20 + "]" * 20
    with pytest.raises(ConfigError, match=r"with its --set overrides: tables and arrays nested \d+ deep"):
        load_service_config(SHIPPED, [f"{key}={value}"])


def test_brackets_in_strings_and_comments_do_not_count(tmp_path: Path) -> None:
    deep = "[" * 200 + "{" * 200
    assert toml_nesting(f'x = "{deep}"\ny = \'{deep}\'\nz = \'\'\'\n{deep}\n\'\'\'\nw = """{deep}\\""""') == 0
    assert toml_nesting('x = "\\"[[["') == 0  # an escaped quote does not end the string
    assert toml_nesting("[[t]]\nx = [[1], {a = [2]}]") == 3
    load_service_config(_with(tmp_path, f"# {deep}\n"))  # a comment full of brackets is fine
    assert parse_override(f'planner.note="{deep}"')[1] == deep


def test_the_shipped_configs_are_well_within_the_limits() -> None:
    import tomllib

    for path in [SHIPPED, *SHIPPED.parents[2].glob("deploy/*.toml"), *SHIPPED.parents[2].glob("sim/scenarios/*.toml")]:
        text = path.read_text(encoding="utf-8")
        assert len(text.encode()) < MAX_CONFIG_BYTES / 100, path
        assert toml_nesting(text) <= 4 < MAX_NESTING, path
        assert data_nesting(tomllib.loads(text)) <= 5, path


def test_a_scenario_nested_too_deep_is_refused(tmp_path: Path) -> None:
    base = SHIPPED.parents[2] / "sim" / "scenarios" / "one-joint.toml"
    path = _with(tmp_path, "[variants.deep]\nx = " + "[" * DEEP + "]" * DEEP + "\n", base=base)
    with pytest.raises(ScenarioError, match=f"limit of {MAX_NESTING}"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match=f"limit of {MAX_NESTING}"):
        load_scenario("one-joint", ["plant.x=" + "[" * DEEP + "]" * DEEP])
