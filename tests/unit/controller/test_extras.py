"""Optional dependencies (pyproject extras): imported lazily, and when missing one line + exit 2."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from controller.cli import main
from controller.extras import EXTRA_OF, MissingExtraError, require

ROOT = Path(__file__).resolve().parents[3]
PACKAGES = ("controller", "drivers", "sim", "fmu", "tools")


def block(monkeypatch: pytest.MonkeyPatch, *tops: str) -> None:
    """Makes ``import top`` (and of its submodules, loaded or not) fail as if not installed."""
    for name in list(sys.modules):
        if name.partition(".")[0] in tops:
            monkeypatch.setitem(sys.modules, name, None)
    for top in tops:
        monkeypatch.setitem(sys.modules, top, None)


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    assert "Traceback" not in text
    return lines[0]


def test_require_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    block(monkeypatch, "toppra")
    with pytest.raises(MissingExtraError) as info:
        require("toppra.algorithm", "the yardstick")
    assert str(info.value) == "the yardstick needs toppra, which is not installed: pip install 'ebplan[bench]'"
    assert info.value.extra == "bench"
    with pytest.raises(ValueError, match="not an optional dependency"):
        require("numpy", "x")


def test_every_extra_module_is_one_of_pyproject() -> None:
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for module, extra in EXTRA_OF.items():
        # a distribution's name may spell the module's "_" as "-" (copp-py provides copp_py)
        assert any(req.replace("-", "_").startswith(module) for req in extras[extra]), (module, extra)


def test_plot_without_matplotlib(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    trace = tmp_path / "trace.csv"
    trace.write_text("t,budget,v,s\n0,1,1,0\n")
    block(monkeypatch, "matplotlib")
    assert main(["plot", str(trace)]) == 2
    assert one_line(capsys.readouterr().err) == (
        "ebplan plot needs matplotlib, which is not installed: pip install 'ebplan[plot]'"
    )


def test_sim_plot_without_matplotlib_fails_before_running(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    block(monkeypatch, "matplotlib")
    assert main(["sim", "rr-planar", "--out", str(tmp_path / "o"), "--plot", "--quiet"]) == 2
    assert "pip install 'ebplan[plot]'" in one_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_fmu_build_without_fmpy(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """Building needs no FMPy (the project's own FMI headers); validating does, when asked for."""
    block(monkeypatch, "fmpy")
    out = tmp_path / "X.fmu"
    assert main(["fmu", "build", "rr-planar", "-o", str(out)]) == 0  # validation skipped
    assert out.stat().st_size > 0
    assert "not validated: FMPy is not installed (pip install 'ebplan[fmu]')" in capsys.readouterr().out
    explicit = tmp_path / "Y.fmu"
    assert main(["fmu", "build", "rr-planar", "--validate", "-o", str(explicit)]) == 2
    assert one_line(capsys.readouterr().err) == (
        "ebplan fmu build --validate needs fmpy, which is not installed: pip install 'ebplan[fmu]'"
    )
    assert not explicit.exists()  # refused before building


def test_cosim_without_fmpy(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    block(monkeypatch, "fmpy")
    assert main(["fmu", "cosim", "rr-planar", "--fmu", str(tmp_path / "none.fmu"), "--out", str(tmp_path)]) == 2
    assert "pip install 'ebplan[fmu]'" in one_line(capsys.readouterr().err)


def test_every_module_imports_without_the_extras() -> None:
    """In a fresh interpreter where the extras cannot be imported, every module of the project
    imports, except those that exist for an extra, which raise MissingExtraError."""
    code = textwrap.dedent(f"""
        import importlib, importlib.abc, pkgutil, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.partition(".")[0] in {sorted(EXTRA_OF)!r}:
                    raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        sys.meta_path.insert(0, Block())
        from controller.extras import MissingExtraError
        optional = []
        for top in {PACKAGES!r}:
            pkg = importlib.import_module(top)
            for info in pkgutil.walk_packages(pkg.__path__, top + "."):
                if info.name.endswith("._ebplan_kernel"):  # the C kernel: a plain library, no module
                    continue
                try:
                    importlib.import_module(info.name)
                except MissingExtraError:
                    optional.append(info.name)
        print(" ".join(optional))
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["sim.scenarios.plots"]


def _optional_imports(tree: ast.AST) -> list[tuple[ast.Import | ast.ImportFrom, str]]:
    found: list[tuple[ast.Import | ast.ImportFrom, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names = [node.module or ""]
        else:
            continue
        found.extend((node, n) for n in names if n.partition(".")[0] in EXTRA_OF)
    return found


def _requires(node: ast.AST) -> str | None:
    """The package of a ``require("pkg.module", ...)`` call, else None."""
    if (
        isinstance(node, ast.Call)
        and getattr(node.func, "id", None) == "require"
        and node.args
        and isinstance(node.args[0], ast.Constant)
    ):
        return str(node.args[0].value).partition(".")[0]
    return None


def test_extras_are_imported_only_after_require() -> None:
    """Static check: no import statement of an extra's package at module level, and inside a
    function only after a ``require(...)`` call of that package (which gives the one-line error)."""
    bad = []
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            funcs = [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)]
            for node, name in _optional_imports(tree):
                owner = [f for f in funcs if f.lineno <= node.lineno <= (f.end_lineno or f.lineno)]
                required = owner and any(
                    isinstance(c, ast.Call) and _requires(c) == name.partition(".")[0] and c.lineno < node.lineno
                    for c in ast.walk(owner[-1])
                )
                if not required:
                    bad.append(f"{path.relative_to(ROOT)}:{node.lineno} imports {name}")
    assert bad == []
