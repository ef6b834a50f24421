"""The command line: one spelling of each noun and flag, --version, help for users, completion,
progress that suits where it is written, the renamed spellings."""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import build_parser, main, version
from controller.progress import Progress

ROOT = Path(__file__).resolve().parents[3]


def _commands(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> dict[tuple[str, ...], argparse.ArgumentParser]:
    out = {path: parser}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.update(_commands(sub, (*path, name)))
    return out


COMMANDS = _commands(build_parser())


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {s: a for a in parser._actions for s in a.option_strings}


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("ebplan ")
    assert "kernel" in out
    assert out.strip() == version()


@pytest.mark.parametrize("path", sorted(COMMANDS), ids=lambda p: " ".join(p) or "ebplan")
def test_every_command_has_help_for_users(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*path, "--help"]) == 0
    text = capsys.readouterr().out
    assert "The ``ebplan`` command line" not in text
    for action in COMMANDS[path]._actions:
        if action.help is not argparse.SUPPRESS and not isinstance(action, argparse._SubParsersAction):
            assert action.help, (path, action.dest)  # every argument says what it is


def test_one_spelling_of_config_and_scenario() -> None:
    """--config is a service configuration wherever it is offered; a scenario is always the
    positional SCENARIO, with --variant and --set beside it."""
    for path, parser in COMMANDS.items():
        opts = _options(parser)
        cfg = opts.get("--config")
        if cfg is not None and cfg.help is not argparse.SUPPRESS:
            assert cfg.help is not None, path
            assert "service configuration" in cfg.help, path
        positional = [a for a in parser._actions if not a.option_strings and a.dest == "scenario"]
        if positional:
            assert positional[0].metavar == "SCENARIO", path
            assert {"--variant", "--set"} <= set(opts), path
    for path in (("sim",), ("fmu", "build"), ("fmu", "plant"), ("fmu", "cosim"), ("calibrate",)):
        assert any(a.dest == "scenario" for a in COMMANDS[path]._actions), path
    assert ("cosim",) not in COMMANDS  # under fmu now
    for path in (("monitor",), ("record",), ("view",)):
        assert {"--connect", "--prefix", "--mode", "--duration"} <= set(_options(COMMANDS[path])), path


def test_a_scenario_given_as_config_is_refused_with_the_right_spelling(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fmu", "cosim", "rr-planar", "--fmu", "x.fmu", "--config", "rr-planar"]) == 2
    assert "--config names a service configuration" in capsys.readouterr().err


def test_renamed_spellings_still_work_once_with_a_note(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.fmu"
    assert main(["fmu", "build", "--config", "rr-planar", "-o", str(out), "--no-validate"]) == 0
    assert out.exists()
    err = capsys.readouterr().err
    assert "`fmu build --config SCENARIO` is now `ebplan fmu build SCENARIO`" in err
    assert main(["cosim", "--help"]) == 0
    assert "`ebplan cosim` is now `ebplan fmu cosim`" in capsys.readouterr().err


def test_sim_list_names_the_variants(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["sim", "--list"]) == 0
    out = capsys.readouterr().out
    assert "rr-planar" in out
    assert "variants: newton, optimal, plant-linearized, v0-10, v0-200" in out


def test_calibrate_says_what_it_needs(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["calibrate"]) == 2
    err = capsys.readouterr().err
    assert "a scenario" in err
    assert "--service" in err
    assert "tetis-joint" in err


def test_completion_knows_the_commands_options_and_scenarios(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["completion", "bash"]) == 0
    script = capsys.readouterr().out
    assert "complete -o filenames -F _ebplan ebplan" in script
    assert '"fmu") words="build plant cosim"' in script
    assert "rr-planar" in script
    assert "--history" not in script
    record = '"record") words=""; opts="--help --connect --prefix --mode --credentials --duration --wait --out --ros2"'
    assert record in script
    bash = subprocess.run(["bash", "-n"], input=script, text=True, capture_output=True, check=False)
    assert bash.returncode == 0, bash.stderr


def test_completion_completes_in_bash() -> None:
    script = build_completion()
    probe = script + '\nCOMP_WORDS=(ebplan fmu b); COMP_CWORD=2; _ebplan; echo "${COMPREPLY[@]}"\n'
    probe += 'COMP_WORDS=(ebplan sim rr); COMP_CWORD=2; _ebplan; echo "${COMPREPLY[@]}"\n'
    probe += 'COMP_WORDS=(ebplan record --co); COMP_CWORD=2; _ebplan; echo "${COMPREPLY[@]}"\n'
    out = subprocess.run(["bash", "-c", probe], text=True, capture_output=True, check=True).stdout.splitlines()
    assert out == ["build", "rr-planar", "--connect"]


def build_completion() -> str:
    from controller.commands.completion import bash_script

    return bash_script(build_parser())


def test_progress_on_a_terminal_redraws_and_in_a_pipe_writes_plain_lines() -> None:
    piped = io.StringIO()
    p = Progress(piped, every_s=0.0, tty=False)
    for k in range(3):
        p.update(f"s = {k}")
    p.done("done")
    assert "\r" not in piped.getvalue()
    assert piped.getvalue().splitlines() == ["s = 0", "s = 1", "s = 2", "done"]
    term = io.StringIO()
    t = Progress(term, tty=True)
    t.update("s = 0.5")
    t.done("s = 1")
    assert term.getvalue() == "\rs = 0.5\rs = 1  \n"


def test_sim_progress_into_a_pipe_is_a_few_plain_lines(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "sim", "one-joint", "--set", "run.max_s=0.5", "--out", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "\r" not in proc.stderr
    assert len(proc.stderr.splitlines()) <= 5
    assert f"wrote {tmp_path / 'run.mcap'}" in proc.stdout


def test_the_run_banner_says_config_bus_telemetry_and_outputs() -> None:
    from controller.config import load_service_config
    from controller.service.entry import banner

    text = banner(load_service_config(None, ["planner.v0=30"]), None, ["planner.v0=30"], "out/demo")
    assert "config the embedded demo (controller/config/demo.toml) with 1 --set override" in text
    assert "4 simulated EPOS2 drives" in text
    assert "ebplan/tetis/** on tcp/127.0.0.1:7447" in text
    assert "out/demo/<UTC start>-<id>/ (and out/demo/latest): trace.csv, run.mcap, summary.json" in text
