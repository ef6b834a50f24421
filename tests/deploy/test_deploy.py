"""deploy/: the systemd unit passes systemd-analyze, its exposure stays low, the configs load."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from controller.config import load_service_config

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
ANALYZE = shutil.which("systemd-analyze")
VENV_PYTHON = "/opt/ebplan/current/bin/python"

needs_analyze = pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze not installed")


def analyze(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``systemd-analyze *args``, its output captured (only in tests marked ``needs_analyze``)."""
    assert ANALYZE is not None
    return subprocess.run([ANALYZE, *args], capture_output=True, text=True, check=False, env=env)


def rendered_unit(tmp_path: Path) -> Path:
    """The shipped unit with ExecStart pointing at this environment's interpreter (verify checks it exists)."""
    text = (DEPLOY / "ebplan.service").read_text()
    assert VENV_PYTHON in text
    unit = tmp_path / "ebplan.service"
    unit.write_text(text.replace(VENV_PYTHON, sys.executable))
    return unit


def exec_start() -> list[str]:
    (line,) = [ln for ln in (DEPLOY / "ebplan.service").read_text().splitlines() if ln.startswith("ExecStart=")]
    return line.removeprefix("ExecStart=").split()


def test_unit_runs_the_venv_interpreter_not_a_script() -> None:
    """No shebang in the way (a staged venv's scripts would carry the staging path), the working
    directory off sys.path (-P), and the command line is the CLI's."""
    argv = exec_start()
    assert argv[:4] == [VENV_PYTHON, "-P", "-m", "controller.cli"]
    assert argv[4:] == ["serve", "--config", "/etc/ebplan/config.toml", "--out", "/var/lib/ebplan/runs"]
    from controller.daemon.entry import build_parser

    args = build_parser().parse_args(argv[5:])
    assert args.config == "/etc/ebplan/config.toml"
    assert args.out == "/var/lib/ebplan/runs"


def test_the_docs_quote_the_units_command_line() -> None:
    """Every `ExecStart=…` the docs quote is the unit's (``…`` stands for any part of it): the
    unit runs ``-m controller.cli serve``, a quote of ``run`` there was wrong."""
    unit = " ".join(exec_start())
    quoted = [
        (doc.name, " ".join(m.group(1).removeprefix("ExecStart=").split()))
        for doc in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
        for m in re.finditer(r"`(ExecStart=[^`]+)`", doc.read_text())  # `ExecStart=` alone names the key
    ]
    assert len(quoted) >= 2, quoted  # docs/service.md quotes it twice
    for name, text in quoted:
        pattern = ".*".join(re.escape(part) for part in text.split("…"))
        assert re.fullmatch(pattern, unit), f"{name}: ExecStart={text} is not the unit's ExecStart={unit}"


def test_unit_restarts_a_crash_but_not_a_configuration_error() -> None:
    """The daemon always starts idle (never moving), so a crash (4) or a kill restarts it; only a
    configuration error (2) does not."""
    text = (DEPLOY / "ebplan.service").read_text()
    assert re.search(r"^Restart=on-failure$", text, re.M)
    assert re.search(r"^RestartPreventExitStatus=2$", text, re.M)
    assert re.search(r"^ExecReload=/bin/kill -HUP \$MAINPID$", text, re.M)
    assert re.search(r"^StartLimitBurst=\d+$", text, re.M)


@needs_analyze
def test_unit_passes_systemd_analyze_verify_without_any_output(tmp_path: Path) -> None:
    proc = analyze("verify", str(rendered_unit(tmp_path)), env=dict(os.environ, SYSTEMD_LOG_COLOR="0"))
    assert proc.returncode == 0
    assert proc.stdout + proc.stderr == ""  # warnings alone keep rc 0: any output is a failure


@needs_analyze
def test_a_broken_unit_is_caught(tmp_path: Path) -> None:
    unit = tmp_path / "ebplan.service"
    unit.write_text((DEPLOY / "ebplan.service").read_text().replace("Type=notify", "Type=notfy"))
    proc = analyze("verify", str(unit))
    assert proc.stdout + proc.stderr != ""


#: what `systemd-analyze security` may still flag, each needed (see the comments in the unit):
#: CAN, netlink, sd_notify's AF_UNIX, Zenoh's AF_INET/AF_INET6, real-time priority, the host
#: network (can0), loopback IP, ProtectClock's implicit DeviceAllow=char-rtc r, no root image
ACCEPTED_EXPOSURES = {
    "RootDirectory=/RootImage=",
    "RestrictAddressFamilies=~AF_NETLINK",
    "RestrictAddressFamilies=~AF_UNIX",
    "RestrictAddressFamilies=~…",
    "RestrictAddressFamilies=~AF_(INET|INET6)",
    "RestrictRealtime=",
    "PrivateNetwork=",
    "DeviceAllow=",
    "IPAddressDeny=",
}


@needs_analyze
def test_security_exposure_is_low(tmp_path: Path) -> None:
    proc = analyze("security", "--offline=yes", str(rendered_unit(tmp_path)))
    match = re.search(r"Overall exposure level for \S+: ([0-9.]+)", proc.stdout + proc.stderr)
    assert match, proc.stdout + proc.stderr
    assert float(match.group(1)) <= 1.3, proc.stdout  # 1.8 before PrivateUsers, PrivateMounts, RemoveIPC, IP, MDWE
    flagged = {line.split()[1] for line in proc.stdout.splitlines() if line.startswith("✗")}
    assert flagged, proc.stdout  # the parse found the table
    assert flagged <= ACCEPTED_EXPOSURES, sorted(flagged - ACCEPTED_EXPOSURES)


def test_unit_allows_only_loopback_ip_and_no_wx_memory() -> None:
    """The settings behind the score, by name (a drop-in may widen IPAddressAllow= for a LAN
    router; the shipped unit does not)."""
    settings = [
        line.strip()
        for line in (DEPLOY / "ebplan.service").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    for expected in (
        "IPAddressDeny=any",
        "IPAddressAllow=localhost",
        "MemoryDenyWriteExecute=yes",
        "PrivateUsers=yes",
        "PrivateMounts=yes",
        "RemoveIPC=yes",
    ):
        assert expected in settings, expected
    assert [s for s in settings if s.startswith("IPAddressAllow=")] == ["IPAddressAllow=localhost"]


def test_unit_is_a_notify_service_with_a_watchdog() -> None:
    text = (DEPLOY / "ebplan.service").read_text()
    assert "Type=notify" in text
    assert re.search(r"^WatchdogSec=\d", text, re.M)
    assert "KillSignal=SIGTERM" in text


def test_install_script_is_valid_bash() -> None:
    subprocess.run(["bash", "-n", str(DEPLOY / "install.sh")], check=True)


def test_shipped_configuration_validates() -> None:
    cfg = load_service_config(ROOT / "controller" / "config" / "demo.toml")
    assert cfg.sim.enabled
    assert cfg.drives.interface == "virtual"
    assert cfg.telemetry.listen == ["tcp/127.0.0.1:7447"]  # loopback only by default


# ---- deploy/install.sh ------------------------------------------------------------------


def run_install(tmp_path: Path, python: str, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, DESTDIR=str(tmp_path / "root"), PYTHON=python)
    return subprocess.run(
        ["bash", str(DEPLOY / "install.sh"), "--no-systemctl", *args],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )


def fake_interpreter(tmp_path: Path, executable: str, stdlib: str = "/usr/lib/python3.11") -> str:
    """A stand-in interpreter that reports these real paths (install.sh asks the interpreter)."""
    fake = tmp_path / "fake-python"
    fake.write_text(
        "#!/bin/sh\n"
        f'case "$*" in *realpath*) printf "%s\\n%s\\n" "{executable}" "{stdlib}" ;;\n'
        f'  *) exec "{sys.executable}" "$@" ;; esac\n'
    )
    fake.chmod(0o755)
    return str(fake)


@pytest.mark.parametrize("home", ["/root/.pyenv/versions/3.11.7/bin/python3.11", "/home/dev/.venv/bin/python3"])
def test_install_refuses_an_interpreter_under_a_home_directory(tmp_path: Path, home: str) -> None:
    proc = run_install(tmp_path, fake_interpreter(tmp_path, home))
    assert proc.returncode == 2
    assert f"resolves to {home}, under a home directory" in proc.stderr
    assert "PYTHON=/usr/bin/python3" in proc.stderr
    assert not (tmp_path / "root" / "opt").exists()  # refused before anything is made


def test_install_refuses_an_interpreter_with_a_home_directory_stdlib(tmp_path: Path) -> None:
    proc = run_install(tmp_path, fake_interpreter(tmp_path, "/usr/bin/python3.11", "/home/dev/py/lib/python3.11"))
    assert proc.returncode == 2
    assert "under a home directory" in proc.stderr


def test_install_refuses_an_interpreter_that_is_not_world_executable(tmp_path: Path) -> None:
    private = tmp_path / "private"
    private.mkdir(mode=0o700)
    (private / "python3").write_bytes(b"")
    (private / "python3").chmod(0o755)
    proc = run_install(tmp_path, fake_interpreter(tmp_path, str(private / "python3")))
    assert proc.returncode == 2
    assert f"{private} is not world-executable" in proc.stderr


@pytest.mark.skipif(
    not os.path.realpath(sys.executable).startswith(("/root/", "/home/")),
    reason="this interpreter is not under a home directory",
)
def test_install_refuses_this_home_directory_interpreter(tmp_path: Path) -> None:
    proc = run_install(tmp_path, sys.executable)
    assert proc.returncode == 2
    assert "under a home directory" in proc.stderr


def test_sysusers_and_tmpfiles_record_the_user_and_the_config_owner() -> None:
    sysusers = [ln.split() for ln in (DEPLOY / "ebplan.sysusers").read_text().splitlines() if ln and ln[0] != "#"]
    assert sysusers == [["u", "ebplan", "-", '"ebplan', 'controller"', "/var/lib/ebplan", "/usr/sbin/nologin"]]
    tmpfiles = [ln.split() for ln in (DEPLOY / "ebplan.tmpfiles").read_text().splitlines() if ln and ln[0] != "#"]
    assert tmpfiles == [
        ["z", "/etc/ebplan/config.toml", "0640", "root", "ebplan", "-"],
        ["z", "/etc/ebplan/users", "0640", "root", "ebplan", "-"],  # the daemon reads its logins
        ["z", "/etc/ebplan/operator.cred", "0600", "root", "root", "-"],
    ]


def install_with_a_stand_in(tmp_path: Path) -> subprocess.CompletedProcess[str]:
    """install.sh staged with the stand-in interpreter of test_upgrade (what it does with the
    files and links is the subject; a real venv is the slow test's)."""
    from tests.deploy.test_upgrade import FAKE_PYTHON

    fake = tmp_path / "python"
    fake.write_text(FAKE_PYTHON)
    fake.chmod(0o755)
    wheel = tmp_path / "ebplan-0.1.0-py3-none-any.whl"
    wheel.write_bytes(b"")
    env = {k: v for k, v in os.environ.items() if k != "FAKE_PIP_FAIL"}
    env.update(DESTDIR=str(tmp_path / "root"), PYTHON=str(fake))
    return subprocess.run(
        ["bash", str(DEPLOY / "install.sh"), "--no-systemctl", "--wheel", str(wheel)],
        capture_output=True,
        text=True,
        check=False,
        env=env,
    )


def test_install_puts_ebplan_on_path_through_current(tmp_path: Path) -> None:
    """`sudo ebplan ctl ...` (docs/commissioning.md, install.sh's own hint) needs `ebplan` on
    sudo's secure_path: /usr/local/bin/ebplan -> /opt/ebplan/current/bin/ebplan, kept on a
    re-install; a file there that is not a link is left alone and named."""
    link = tmp_path / "root/usr/local/bin/ebplan"
    first = install_with_a_stand_in(tmp_path)
    assert first.returncode == 0, first.stderr
    assert os.readlink(link) == "/opt/ebplan/current/bin/ebplan"
    assert "linked /usr/local/bin/ebplan -> /opt/ebplan/current/bin/ebplan" in first.stdout
    again = install_with_a_stand_in(tmp_path)
    assert again.returncode == 0, again.stderr
    assert os.readlink(link) == "/opt/ebplan/current/bin/ebplan"
    assert "linked" not in again.stdout  # already ours: untouched
    link.unlink()
    link.write_text("#!/bin/sh\n# a pip-installed script\n")
    theirs = install_with_a_stand_in(tmp_path)
    assert theirs.returncode == 0, theirs.stderr
    assert link.read_text() == "#!/bin/sh\n# a pip-installed script\n"
    assert "/usr/local/bin/ebplan exists and is not a link; left alone" in theirs.stderr


SYSTEM_PYTHON = "/usr/bin/python3"


@pytest.mark.slow
@pytest.mark.skipif(not os.access(SYSTEM_PYTHON, os.X_OK), reason="no /usr/bin/python3")
def test_install_stages_into_a_destdir(tmp_path: Path) -> None:
    """install.sh with DESTDIR (about a minute: the runtime.lock install): a venv of the system
    interpreter, the config 0640 and never overwritten, the user and owner recorded, no staging
    path left; applying the records to the staged root (systemd-sysusers/-tmpfiles --root, as
    root) gives root:ebplan. scripts/check-wheel (CI) stages the same way and runs it."""
    root = tmp_path / "root"
    proc = run_install(tmp_path, SYSTEM_PYTHON)
    assert proc.returncode == 0, proc.stderr
    venv = root / "opt/ebplan/current"
    assert os.readlink(venv).startswith("venvs/")  # current -> venvs/<version>-<lock hash>
    real = os.path.realpath(venv / "bin/python")
    assert not real.startswith(("/root/", "/home/")), real
    cfg = (venv / "pyvenv.cfg").read_text()
    assert "home = /usr/bin" in cfg
    assert str(root) not in cfg
    for script in (venv / "bin").iterdir():
        if script.is_file() and not script.is_symlink():
            assert str(root) not in script.read_text(errors="replace"), script
    final = "/opt/ebplan/" + os.readlink(venv)
    assert (venv / "bin/ebplan").read_text().startswith(f"#!{final}/bin/python\n")
    conf = root / "etc/ebplan/config.toml"
    assert conf.stat().st_mode & 0o777 == 0o640
    users, cred = root / "etc/ebplan/users", root / "etc/ebplan/operator.cred"  # the template's [commands]
    assert (users.stat().st_mode & 0o777, cred.stat().st_mode & 0o777) == (0o640, 0o600)
    login = users.read_text()
    assert re.fullmatch(r"operator:[0-9a-f]{36}\n", login)
    assert cred.read_text() == login
    assert (root / "usr/lib/tmpfiles.d/ebplan.conf").read_text() == (DEPLOY / "ebplan.tmpfiles").read_text()
    assert (root / "usr/lib/sysusers.d/ebplan.conf").read_text() == (DEPLOY / "ebplan.sysusers").read_text()
    assert (root / "etc/systemd/system/ebplan.service").exists()
    # `ebplan` on PATH: the link resolves into the staged venv (its target is the final path)
    assert os.readlink(root / "usr/local/bin/ebplan") == "/opt/ebplan/current/bin/ebplan"
    assert (venv / "bin/ebplan").is_file()
    smoke = subprocess.run(
        [
            str(venv / "bin/python"),
            "-P",
            "-c",
            "from controller.planner import _binding; print(_binding._built_library())",
        ],
        capture_output=True,
        text=True,
        check=True,
        cwd="/",
    )
    # the wheel's prebuilt kernel, no compile on demand (current -> venvs/<id>: the resolved path)
    assert smoke.stdout.strip().startswith(os.path.realpath(venv))

    conf.write_text("# the site's configuration\n")
    build = subprocess.run(
        [str(ROOT / "scripts/build-wheel"), str(tmp_path / "dist")],
        capture_output=True,
        text=True,
        check=True,
        env=dict(os.environ, BUILD_PYTHON=sys.executable),
    )
    again = run_install(tmp_path, SYSTEM_PYTHON, "--wheel", build.stdout.strip())  # a prebuilt wheel, the venv replaced
    assert again.returncode == 0, again.stderr
    assert conf.read_text() == "# the site's configuration\n"  # never overwritten
    assert users.read_text() == login  # nor the logins

    sysusers, tmpfiles = shutil.which("systemd-sysusers"), shutil.which("systemd-tmpfiles")
    if os.geteuid() == 0 and sysusers and tmpfiles:
        subprocess.run([sysusers, f"--root={root}"], check=True, capture_output=True)
        subprocess.run([tmpfiles, f"--root={root}", "--create"], check=True, capture_output=True)
        gid = next(
            int(ln.split(":")[2]) for ln in (root / "etc/group").read_text().splitlines() if ln.startswith("ebplan:")
        )
        st = conf.stat()
        assert (st.st_mode & 0o777, st.st_uid, st.st_gid) == (0o640, 0, gid)


def test_unit_restarts_only_what_a_restart_can_fix() -> None:
    """The unit runs the daemon: ``RestartPreventExitStatus=`` lists only a configuration error
    (2); a start-up failure (3), a crash (4) and a kill restart into ``idle``, never moving."""
    text = (DEPLOY / "ebplan.service").read_text()
    match = re.search(r"^RestartPreventExitStatus=(.+)$", text, re.M)
    assert match, "no RestartPreventExitStatus="
    prevented = {int(x) for x in match.group(1).split()}
    assert prevented == {2}
    assert re.search(r"^Restart=on-failure$", text, re.M)
    exec_start = re.search(r"^ExecStart=(.+)$", text, re.M)
    assert exec_start
    assert " serve " in exec_start.group(1)
    assert "--out /var/lib/ebplan/runs" in exec_start.group(1)  # a base directory: one directory per run


def test_shipped_robot_template_validates_and_refuses_to_run() -> None:
    """deploy/config.toml (installed as /etc/ebplan/config.toml): real drives on can0, no simulation,
    telemetry on loopback, every measured value marked TODO; it loads as is, and `run` refuses it
    (exit 2, pointing at docs/commissioning.md) until commissioning.done = true."""
    from controller.config import commissioning_problem

    path = DEPLOY / "config.toml"
    cfg = load_service_config(path)
    assert (cfg.sim.enabled, cfg.drives.interface, cfg.drives.channel) == (False, "socketcan", "can0")
    assert cfg.telemetry.listen == ["tcp/127.0.0.1:7447"]
    assert (cfg.commands.auth, cfg.commands.users_file, cfg.commands.operators) == (
        "usrpwd",
        "/etc/ebplan/users",  # install.sh creates it, and /etc/ebplan/operator.cred
        ["operator"],
    )
    assert not cfg.commissioning.done
    problem = commissioning_problem(cfg)
    assert problem is not None
    assert "docs/commissioning.md" in problem
    assert commissioning_problem(load_service_config(path, ["commissioning.done=true"])) is None
    text = path.read_text()
    for key in (
        "gear_ratio",
        "encoder_lines",
        "sign",
        "zero_offset_rad",
        "continuous_current_ma",
        "output_current_ma",
        "thermal_time_constant_100ms",
    ):
        lines = [ln for ln in text.splitlines() if ln.startswith(f"{key} =")]
        assert len(lines) == 4, key
        assert all("# TODO" in ln for ln in lines), key
    for key in ("measured_per_model", "joint_position_rad", "bitrate"):
        assert any(ln.startswith(key) and "# TODO" in ln for ln in text.splitlines()), key
    install = (DEPLOY / "install.sh").read_text()
    assert '"$here/deploy/config.toml" "$conf"' in install  # what install.sh installs (never overwriting)
    assert "demo.toml" not in install


def test_run_refuses_the_uncommissioned_template() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "run", "--config", str(DEPLOY / "config.toml")],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert "not commissioned (commissioning.done = false)" in proc.stderr
    assert "docs/commissioning.md" in proc.stderr
