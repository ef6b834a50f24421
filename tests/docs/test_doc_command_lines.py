"""Every ``ebplan …`` command line in README.md and docs/*.md is one the program takes: each option
is an option of the real argparse parser of that (sub)command (``controller.cli.build_parser``;
``serve`` and ``ctl`` have their own), each subcommand one of its choices, and a line without
placeholders parses as a whole. (commissioning.md said ``jog … --seconds``; the option is
``--duration``.)

What counts as a command line: a line of a fenced code block, or an inline code span, that starts
with ``ebplan`` (or ``sudo [-u USER]``, ``$``, ``.venv/bin/``, ``/opt/ebplan/current/bin/`` before
it); a ``# comment`` and a trailing ``&`` are dropped, and a span with a word ending in ``:`` is
output (``ebplan run: refused: …``), not a command. Usage notation is read as such: ``[…]``
optional, ``…``/``...`` more of the same, ``a|b`` and `` \\| `` alternatives, an upper-case word
(``FILE``, ``SCENARIO``) a placeholder.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import itertools
import re
import shlex
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PREFIX = re.compile(r"^(?:\$ )?(?:sudo (?:-u \S+ )?)?(?:\.venv/bin/|/opt/ebplan/current/bin/)?ebplan(?:\s|$)")
PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*(?:=.*)?$")


@dataclass(frozen=True)
class Line:
    where: str  #: file:line
    text: str  #: the command line as written (after ``ebplan``)


def command_lines() -> list[Line]:
    """Every ebplan command line of the docs (see the module's documentation)."""
    out: list[Line] = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        fenced = False
        for n, raw in enumerate(text.splitlines(), 1):
            if raw.lstrip().startswith("```"):
                fenced = not fenced
                continue
            if fenced and PREFIX.match(raw.strip()):
                out.append(Line(f"{doc.name}:{n}", raw.strip()))
        prose = re.sub(r"^\s*```.*?^\s*```", "", text, flags=re.S | re.M)  # the blocks are read above
        for m in re.finditer(r"`([^`]+)`", prose):
            span = " ".join(m.group(1).split())
            if PREFIX.match(span):
                n = text.count("\n", 0, text.find(m.group(0))) + 1
                out.append(Line(f"{doc.name}:{n}", span))
    return out


def _words(line: str) -> list[str] | None:
    """The argument words after ``ebplan``, or None for output (a word ending in ``:``)."""
    line = line.split(" #", 1)[0].strip().removesuffix("&").strip()
    words = shlex.split(PREFIX.sub("", line, count=1).replace("\\|", "|"))
    if any(w.endswith(":") for w in words):
        return None
    flat = [w.strip("[]") for w in words]
    return [w for w in flat if w not in ("", "...", "…")]


def _alternatives(words: list[str]) -> list[list[str]]:
    """``a|b`` in a word: one command line per choice (a few at most)."""
    choices = [w.split("|") if "|" in w and not w.startswith("-") else [w] for w in words]
    return [[w for w in combo if w] for combo in itertools.product(*choices)]


@cache
def parsers() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    from controller.cli import build_parser
    from controller.commands.daemon import parsers as delegated

    return build_parser(), delegated()


def _subcommands(p: argparse.ArgumentParser) -> argparse._SubParsersAction[argparse.ArgumentParser] | None:
    for action in p._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    return None


def _is_number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True


def walk(words: list[str]) -> tuple[list[str], int]:
    """The problems of one command line against the parsers, and the number of its leading words
    that select the command (``ctl --connect EP status``: 4, the words before ``status``)."""
    top, delegated = parsers()
    parser, problems, prefix = top, [], 0
    i = 0
    while i < len(words):
        word = words[i]
        if word.startswith("-") and word not in ("-", "--") and not _is_number(word):
            name = word.split("=", 1)[0]
            action = parser._option_string_actions.get(name)
            if action is None:
                problems.append(f"{parser.prog} has no option {name}")
                i += 1
                continue
            takes = action.nargs != 0 and "=" not in word
            optional_value = action.nargs == "?" and (i + 1 >= len(words) or words[i + 1].startswith("-"))
            i += 2 if takes and not optional_value else 1
            continue
        sub = _subcommands(parser)
        if sub is not None:
            if PLACEHOLDER.match(word):
                return problems, i  # COMMAND: nothing further to check
            chosen = sub.choices.get(word)
            if chosen is None:
                problems.append(f"{parser.prog} has no command {word!r} (commands: {', '.join(sub.choices)})")
                return problems, i
            prefix = i
            parser = delegated.get(word, chosen) if parser is top else chosen
        i += 1
    return problems, prefix


def _parse(words: list[str]) -> str:
    """The whole line through argparse (renamed spellings as the CLI takes them); its error, or ""."""
    from controller.cli import _renamed

    top, delegated = parsers()
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        argv = _renamed(list(words))
        try:
            if argv and argv[0] in delegated:
                delegated[argv[0]].parse_args(argv[1:])
            else:
                top.parse_args(argv)
        except SystemExit as exc:
            last = err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else ""
            # prose names a command or an option without all of it (`ebplan plot`, `ebplan run
            # --config`): only what is missing at the end is forgiven
            fragment = "the following arguments are required" in last or (
                "expected one argument" in last and argv[-1].startswith("-")
            )
            if exc.code not in (0, None) and not fragment:
                return last
    return ""


def check(line: Line) -> list[str]:
    from controller.cli import _renamed

    words = _words(line.text)
    if words is None:
        return []
    with contextlib.redirect_stderr(io.StringIO()):  # a former spelling: as the CLI takes it (with a note)
        words = _renamed(words)
    pieces: list[list[str]] = []
    current: list[str] = []
    for w in words:  # " | " between words: alternatives of the command the first one selects
        if w == "|":
            pieces.append(current)
            current = []
        else:
            current.append(w)
    pieces.append(current)
    problems: list[str] = []
    _, prefix_len = walk(pieces[0])
    head = pieces[0][:prefix_len]
    for k, piece in enumerate(pieces):
        for alt in _alternatives(piece if k == 0 else head + piece):
            found, _ = walk(alt)
            problems += found
            if not found and not any(PLACEHOLDER.match(w) for w in alt):
                error = _parse(alt)
                if error:
                    problems.append(f"ebplan {' '.join(alt)}: {error}")
    return problems


def test_the_docs_have_command_lines_to_check() -> None:
    lines = command_lines()
    assert len(lines) > 100
    assert any("ctl jog" in line.text for line in lines)


@pytest.mark.parametrize("line", command_lines(), ids=lambda line: line.where)
def test_a_command_line_of_the_docs_is_one_the_program_takes(line: Line) -> None:
    assert check(line) == [], f"{line.where}: {line.text}"


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("ebplan ctl jog N 0.05 --seconds 1.5", "ebplan ctl jog has no option --seconds"),
        ("ebplan sim tetis-joint --varient optimal", "ebplan sim has no option --varient"),
        ("ebplan fmu simulate rr-planar", "ebplan fmu has no command 'simulate'"),
        ("ebplan drives scan --config F --axis 2", "ebplan drives scan has no option --axis"),
        (
            "ebplan ctl --connect EP status \\| enable \\| jog AXIS V [--seconds S]",
            "ebplan ctl jog has no option --seconds",
        ),
        ("ebplan thesis rr-planar --v0 fast", "invalid float value: 'fast'"),
    ],
)
def test_the_check_catches_what_the_program_refuses(text: str, problem: str) -> None:
    problems = check(Line("example", text))
    assert any(problem in p for p in problems), problems


def test_the_check_leaves_usage_notation_and_output_alone() -> None:
    for text in (
        "ebplan serve [--config FILE] [--set key=value ...] [--out BASE] [--log-level L]",
        "ebplan fmu build|plant|cosim SCENARIO",
        "ebplan energy-table [--quick] [--extrapolation cubic\\|quadratic]",
        "sudo -u ebplan ebplan serve --config /etc/ebplan/config.toml &    # or: systemctl start ebplan",
        "ebplan run: refused: this configuration is not commissioned",
        "ebplan cosim",  # the former spelling, still taken
    ):
        assert check(Line("example", text)) == [], text


#: options the docs name bare that belong to another program: the drive simulator's
#: (``python -m sim.devices.epos2 --report FILE``, docs/faults.md) and pip's (docs/service.md)
OTHER_PROGRAMS = {"--report", "--no-deps"}


def every_option() -> set[str]:
    """The option strings of every ebplan (sub)command."""
    top, delegated = parsers()
    todo, seen, out = [top, *delegated.values()], set(), set()
    while todo:
        p = todo.pop()
        if id(p) in seen:
            continue
        seen.add(id(p))
        out |= set(p._option_string_actions)
        sub = _subcommands(p)
        if sub is not None:
            todo += list(sub.choices.values())
    return out


def test_an_option_the_docs_name_alone_is_an_option_of_ebplan() -> None:
    """`--seconds` in prose (commissioning.md step 6) named an option no command has."""
    known = every_option()
    unknown = []
    for doc in DOCS:
        for n, line in enumerate(doc.read_text(encoding="utf-8").splitlines(), 1):
            for m in re.finditer(r"`(--[a-z][a-z0-9-]*)(?:=[^`]*)?`", line):
                option = m.group(1)
                if option in known or option in OTHER_PROGRAMS:
                    continue
                unknown.append(f"{doc.name}:{n}: {option}")
    assert unknown == []
