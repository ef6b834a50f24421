"""Does a planner FMU hold a scenario's planner? ``ebplan fmu cosim`` asks before it simulates.

A planner FMU is its parameter block and its tables (``resources/params.txt`` and the ``.f64``
files, ``fmu/resources.py``) run by the kernel compiled into it; its GUID is a digest of its model
name, those resources and the C sources (``fmu.build.planner_guid``). So the check builds, for the
scenario, the resources ``ebplan fmu build`` would write (no compiling) and compares them with the
FMU's, key by key and table by table:

- every key of params.txt but ``budget`` (the budget input's start value: the co-simulation sets
  the input every step) must be equal: ``dim``, ``dt``, ``grid_n``, the lifted system's ``ad*`` /
  ``bd*``, the timing and its settings, ``v0``, ``mu`` …;
- every table must be present in both and hold the same bytes (the path, Φ, Γ, the dynamics).

Equal resources and the GUID this install would give them: the FMU is that build. Equal resources
but another GUID: the FMU was compiled from other sources (another ebplan version); it runs the
same planner tables, which the caller may report. Anything else is a mismatch, named.
Reading a 5 MB FMU and building the scenario's tables takes about a second here.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.planner import Timing

from .build import planner_guid
from .resources import resources

#: params.txt keys the check leaves out: the budget input's start value (the master sets the input)
IGNORED_KEYS = frozenset({"budget"})


class FmuCheckError(ValueError):
    """The file is not a planner FMU of ebplan (not a zip, no modelDescription.xml, no params.txt)."""


@dataclass(frozen=True)
class PlannerFmuContents:
    """What of a planner FMU the check reads."""

    guid: str
    model_identifier: str
    description: str
    params: dict[str, str]  #: params.txt, key → the value as written
    tables: dict[str, bytes]  #: resources/*.f64 by file name


@dataclass(frozen=True)
class FmuCheck:
    """The FMU compared with a planner: ``differences`` empty when it holds that planner."""

    differences: tuple[str, ...]
    guid: str  #: the FMU's
    expected_guid: str  #: what this install's ``ebplan fmu build`` gives the planner (same model name)
    described_scenario: str | None  #: the scenario the FMU's description names, if any

    @property
    def matches(self) -> bool:
        return not self.differences

    @property
    def same_build(self) -> bool:
        """Same resources and the same C sources as this install would compile."""
        return self.matches and self.guid == self.expected_guid


def read_planner_fmu(fmu_path: str | Path) -> PlannerFmuContents:
    """The GUID, model identifier, description, params.txt and tables of a planner FMU."""
    path = Path(fmu_path)
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if "modelDescription.xml" not in names:
                raise FmuCheckError(f"{path}: no modelDescription.xml: not an FMU")
            root = ET.fromstring(zf.read("modelDescription.xml"))
            if "resources/params.txt" not in names:
                raise FmuCheckError(f"{path}: no resources/params.txt: not a planner FMU of ebplan fmu build")
            params_text = zf.read("resources/params.txt").decode("ascii", errors="replace")
            tables = {
                n.removeprefix("resources/"): zf.read(n)
                for n in sorted(names)
                if n.startswith("resources/") and n.endswith(".f64")
            }
    except FileNotFoundError:
        raise FmuCheckError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, OSError) as exc:
        raise FmuCheckError(f"{path}: not an FMU (a zip archive): {exc}") from None
    except ET.ParseError as exc:
        raise FmuCheckError(f"{path}: modelDescription.xml does not parse: {exc}") from None
    cs = root.find("CoSimulation")
    return PlannerFmuContents(
        guid=root.get("guid", ""),
        model_identifier=cs.get("modelIdentifier", "") if cs is not None else "",
        description=root.get("description", ""),
        params=parse_params(params_text),
        tables=tables,
    )


def parse_params(text: str) -> dict[str, str]:
    """``key value`` lines of params.txt (comments and blank lines skipped)."""
    out: dict[str, str] = {}
    for line in text.splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, _, value = line.partition(" ")
        out[key] = value.strip()
    return out


def _number(text: str) -> float:
    try:
        return float(int(text))
    except ValueError:
        return float.fromhex(text)


def _show(text: str | None) -> str:
    """A params.txt value as a person reads it: an integer, or a float's shortest exact form."""
    if text is None:
        return "absent"
    try:
        return str(int(text))
    except ValueError:
        pass
    try:
        return repr(float.fromhex(text))
    except ValueError:
        return text


def _param_differences(got: dict[str, str], want: dict[str, str]) -> list[str]:
    """One entry per differing key; the elements of an array key (``ad0`` … ``ad8``) in one entry."""
    keys = [k for k in [*want, *(k for k in got if k not in want)] if k not in IGNORED_KEYS]
    differing = [k for k in keys if got.get(k) != want.get(k)]
    by_base: dict[str, list[str]] = {}
    for k in differing:
        by_base.setdefault(re.sub(r"\d+$", "", k), []).append(k)
    out: list[str] = []
    for base, ks in by_base.items():
        k = ks[0]
        first = f"{k} {_show(got.get(k))} (scenario {_show(want.get(k))})"
        if len(ks) == 1:
            out.append(first)
        else:
            total = sum(1 for key in keys if re.sub(r"\d+$", "", key) == base)
            out.append(f"{base}* ({len(ks)} of {total} entries differ, e.g. {first})")
    return out


def check_planner_fmu(fmu_path: str | Path, planner: Timing) -> FmuCheck:
    """Compares the FMU at ``fmu_path`` with what ``ebplan fmu build`` writes for ``planner``."""
    fmu = read_planner_fmu(fmu_path)
    budget_start = fmu.params.get("budget")
    budget0 = _number(budget_start) if budget_start is not None else 0.0
    expected = resources(planner, budget0)
    want_params = parse_params(expected["params.txt"].decode("ascii"))
    differences = _param_differences(fmu.params, want_params)
    want_tables = {k: v for k, v in expected.items() if k.endswith(".f64")}
    for name in [*want_tables, *(k for k in fmu.tables if k not in want_tables)]:
        got_t, want_t = fmu.tables.get(name), want_tables.get(name)
        if got_t == want_t:
            continue
        if got_t is None or want_t is None:
            differences.append(
                f"table {name} {'absent' if got_t is None else 'present'} (scenario: "
                f"{'absent' if want_t is None else 'present'})"
            )
        elif len(got_t) != len(want_t):
            differences.append(f"table {name} of {len(got_t) // 8} values (scenario {len(want_t) // 8})")
        else:
            gap = np.max(np.abs(np.frombuffer(got_t, "<f8") - np.frombuffer(want_t, "<f8")))
            differences.append(f"table {name} differs by up to {gap:.3g}")
    named = re.search(r"scenario (\S+?):", fmu.description)
    return FmuCheck(
        differences=tuple(differences),
        guid=fmu.guid,
        expected_guid=planner_guid(fmu.model_identifier, expected),
        described_scenario=named.group(1) if named else None,
    )
