"""controller/logs.py: journald's native protocol when stderr is the journal (a fake journal
socket), sd-daemon priority prefixes when the socket is not there, timestamped lines otherwise."""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import TextIO

import pytest

from controller import logs
from tests.support.journal import FakeJournal


@pytest.fixture
def journal(tmp_path: Path) -> Iterator[FakeJournal]:
    j = FakeJournal(tmp_path / "journal.socket")
    yield j
    j.close()


@pytest.fixture(autouse=True)
def _restore_root_logger() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        if h not in handlers:
            root.removeHandler(h)
            h.close()
    root.setLevel(level)
    logs.set_context(run_id=None, state=None)


def stream_env(path: Path, socket_path: Path | None) -> tuple[TextIO, dict[str, str]]:
    f = path.open("w", encoding="utf-8")
    st = os.fstat(f.fileno())
    env = {"JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}"}
    if socket_path is not None:
        env[logs.SOCKET_ENV] = str(socket_path)
    return f, env


def wait_records(j: FakeJournal, n: int) -> list[dict[str, str]]:
    import time

    deadline = time.monotonic() + 5
    while len(j.records) < n and time.monotonic() < deadline:
        time.sleep(0.01)
    return list(j.records)


def test_stderr_is_the_journal_only_when_journal_stream_names_it(tmp_path: Path) -> None:
    f, env = stream_env(tmp_path / "stderr", None)
    assert logs.stderr_is_journal(f, env)
    other = (tmp_path / "other").open("w")
    assert not logs.stderr_is_journal(other, env)  # a redirected stderr is not the journal
    assert not logs.stderr_is_journal(f, {})
    assert not logs.stderr_is_journal(f, {"JOURNAL_STREAM": "garbage"})
    f.close()
    other.close()


def test_records_go_to_the_journal_with_fields_and_no_timestamp(tmp_path: Path, journal: FakeJournal) -> None:
    f, env = stream_env(tmp_path / "stderr", journal.path)
    handler = logs.setup_logging("debug", stream=f, environ=env)
    assert isinstance(handler, logs.JournalHandler)
    log = logging.getLogger("ebplan.test")
    logs.set_context(run_id="20261216T041417Z-b8667e", state="running")
    log.warning("axis %d: homed", 2, extra=logs.log_fields(axis=2, node_id=3))
    try:
        raise RuntimeError("boom")
    except RuntimeError:
        log.exception("it failed\nover two lines")
    log.debug("quiet")
    first, second, third = wait_records(journal, 3)[:3]
    assert first["MESSAGE"] == "axis 2: homed"  # journald stamps the entry: no second timestamp
    assert (first["PRIORITY"], first["SYSLOG_IDENTIFIER"], first["EBPLAN_LOGGER"]) == ("4", "ebplan", "ebplan.test")
    assert first["CODE_FILE"] == __file__
    assert first["CODE_FUNC"] == "test_records_go_to_the_journal_with_fields_and_no_timestamp"
    assert int(first["CODE_LINE"]) > 0
    assert (first["EBPLAN_RUN_ID"], first["EBPLAN_STATE"]) == ("20261216T041417Z-b8667e", "running")
    assert (first["EBPLAN_AXIS"], first["EBPLAN_NODE_ID"]) == ("2", "3")
    assert second["PRIORITY"] == "3"
    assert second["MESSAGE"].startswith("it failed\nover two lines\nTraceback")  # binary-safe field
    assert "RuntimeError: boom" in second["MESSAGE"]
    assert third["PRIORITY"] == "7"
    assert not re.search(r"\d{4}-\d\d-\d\d", first["MESSAGE"])
    f.close()
    assert (tmp_path / "stderr").read_text() == ""  # nothing duplicated on the stream


def test_a_record_too_large_for_a_datagram_goes_through_a_memfd(tmp_path: Path, journal: FakeJournal) -> None:
    f, env = stream_env(tmp_path / "stderr", journal.path)
    logs.setup_logging("info", stream=f, environ=env)
    big = "x" * 400_000  # above the AF_UNIX datagram limit (net.core.wmem_default)
    logging.getLogger("ebplan.test").info("%s", big)
    (rec,) = wait_records(journal, 1)
    assert rec["MESSAGE"] == big
    assert journal.memfd_records == 1
    f.close()


def test_no_journal_socket_falls_back_to_priority_prefixed_lines(tmp_path: Path) -> None:
    f, env = stream_env(tmp_path / "stderr", tmp_path / "absent.socket")
    handler = logs.setup_logging("info", stream=f, environ=env)
    assert isinstance(handler, logs.PriorityPrefixHandler)
    log = logging.getLogger("ebplan.test")
    log.error("drive fault\nsecond line")
    log.info("started")
    f.close()
    assert (tmp_path / "stderr").read_text() == "<3>drive fault\n<3>second line\n<6>started\n"


def test_a_journal_that_goes_away_falls_back_per_record(tmp_path: Path) -> None:
    j = FakeJournal(tmp_path / "journal.socket")
    f, env = stream_env(tmp_path / "stderr", j.path)
    handler = logs.setup_logging("info", stream=f, environ=env)
    assert isinstance(handler, logs.JournalHandler)
    j.close()
    (tmp_path / "journal.socket").unlink()
    logging.getLogger("ebplan.test").warning("journald restarted")
    f.close()
    assert (tmp_path / "stderr").read_text() == "<4>journald restarted\n"
    assert handler.fell_back == 1


def test_on_a_terminal_plain_timestamped_lines(tmp_path: Path) -> None:
    f = (tmp_path / "stderr").open("w")
    logs.setup_logging("warning", stream=f, environ={})
    logging.getLogger("ebplan.test").warning("hello")
    logging.getLogger("ebplan.test").info("not shown")
    f.close()
    line = (tmp_path / "stderr").read_text()
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} WARNING ebplan.test: hello\n", line), line


def test_unknown_level_is_refused() -> None:
    with pytest.raises(ValueError, match="one of debug, info, warning, error"):
        logs.setup_logging("verbose")
