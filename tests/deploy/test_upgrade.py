"""deploy/upgrade.sh and deploy/rollback.sh on a staged tree (DESTDIR): versioned venvs, the
`current` and `previous` symlinks switched atomically, a failed build changes nothing. The fast
tests build with a stand-in interpreter (what the scripts do with the links is the subject); the
slow one installs, upgrades and rolls back real venvs of the system interpreter."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
LOCK = ROOT / "requirements" / "runtime.lock"

#: a stand-in interpreter: `-m venv DIR` makes a venv of itself, pip records the wheel it installs
#: (and fails when FAKE_PIP_FAIL is set), everything else succeeds
FAKE_PYTHON = """#!/bin/sh
if [ "$1" = -m ] && [ "$2" = venv ]; then
  mkdir -p "$3/bin"; cp "$0" "$3/bin/python"; echo "home = /usr/bin" >"$3/pyvenv.cfg"; exit 0
fi
if [ "$1" = -m ] && [ "$2" = pip ]; then
  for a in "$@"; do case "$a" in *.whl)
    [ -n "$FAKE_PIP_FAIL" ] && exit 1
    basename "$a" >"$(dirname "$(dirname "$0")")/wheel.txt" ;; esac; done
  exit 0
fi
exit 0
"""


def lock_hash() -> str:
    return hashlib.sha256(LOCK.read_bytes()).hexdigest()[:12]


@pytest.fixture
def staged(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A staged root with 0.1.0 installed (venvs/0.1.0-<hash>, current -> it) and a fake interpreter."""
    root = tmp_path / "root"
    venvs = root / "opt/ebplan/venvs"
    (venvs / f"0.1.0-{lock_hash()}" / "bin").mkdir(parents=True)
    os.symlink(f"venvs/0.1.0-{lock_hash()}", root / "opt/ebplan/current")
    fake = tmp_path / "python"
    fake.write_text(FAKE_PYTHON)
    fake.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k != "FAKE_PIP_FAIL"}
    env.update(DESTDIR=str(root), PYTHON=str(fake))
    return root, env


def wheel(tmp_path: Path, version: str) -> Path:
    w = tmp_path / f"ebplan-{version}-py3-none-any.whl"
    w.write_bytes(b"")
    return w


def script(name: str, env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["bash", str(DEPLOY / name), "--no-systemctl", *args], capture_output=True, text=True, check=False, env=env
    )


def links(root: Path) -> tuple[str, str | None]:
    base = root / "opt/ebplan"
    prev = os.readlink(base / "previous") if (base / "previous").is_symlink() else None
    return os.readlink(base / "current"), prev


def test_upgrade_builds_a_versioned_venv_and_keeps_the_previous(
    tmp_path: Path, staged: tuple[Path, dict[str, str]]
) -> None:
    root, env = staged
    h = lock_hash()
    proc = script("upgrade.sh", env, "--wheel", str(wheel(tmp_path, "0.2.0")))
    assert proc.returncode == 0, proc.stderr
    assert links(root) == (f"venvs/0.2.0-{h}", f"venvs/0.1.0-{h}")
    assert (root / f"opt/ebplan/venvs/0.2.0-{h}/wheel.txt").read_text().strip() == "ebplan-0.2.0-py3-none-any.whl"
    assert f"current: /opt/ebplan/venvs/0.2.0-{h}; previous: /opt/ebplan/venvs/0.1.0-{h}" in proc.stdout
    # a third version: the oldest goes, two are kept (the running one and the one to roll back to)
    proc = script("upgrade.sh", env, "--wheel", str(wheel(tmp_path, "0.3.0")))
    assert proc.returncode == 0, proc.stderr
    assert links(root) == (f"venvs/0.3.0-{h}", f"venvs/0.2.0-{h}")
    assert sorted(p.name for p in (root / "opt/ebplan/venvs").iterdir()) == [f"0.2.0-{h}", f"0.3.0-{h}"]


def test_another_lock_is_another_venv(tmp_path: Path, staged: tuple[Path, dict[str, str]]) -> None:
    root, env = staged
    lock = tmp_path / "runtime.lock"
    lock.write_text(LOCK.read_text() + "# moved pins\n")
    other = hashlib.sha256(lock.read_bytes()).hexdigest()[:12]
    proc = script("upgrade.sh", env, "--wheel", str(wheel(tmp_path, "0.1.0")), "--lock", str(lock))
    assert proc.returncode == 0, proc.stderr
    assert links(root) == (f"venvs/0.1.0-{other}", f"venvs/0.1.0-{lock_hash()}")


def test_a_failed_build_changes_nothing(tmp_path: Path, staged: tuple[Path, dict[str, str]]) -> None:
    root, env = staged
    before = links(root)
    proc = script("upgrade.sh", dict(env, FAKE_PIP_FAIL="1"), "--wheel", str(wheel(tmp_path, "0.2.0")))
    assert proc.returncode != 0
    assert links(root) == before
    assert sorted(p.name for p in (root / "opt/ebplan/venvs").iterdir()) == [f"0.1.0-{lock_hash()}"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((), "--wheel FILE is required"),
        (("--wheel", "/nonexistent/ebplan-1-py3-none-any.whl"), "no wheel"),
        (("--wheel", "README.md"), "not an ebplan wheel"),
    ],
)
def test_upgrade_refuses_bad_arguments(
    staged: tuple[Path, dict[str, str]], args: tuple[str, ...], message: str
) -> None:
    _, env = staged
    proc = subprocess.run(
        ["bash", str(DEPLOY / "upgrade.sh"), "--no-systemctl", *args],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert message in proc.stderr


def test_upgrade_needs_an_install(tmp_path: Path) -> None:
    env = dict(os.environ, DESTDIR=str(tmp_path / "empty"))
    proc = script("upgrade.sh", env, "--wheel", str(wheel(tmp_path, "0.2.0")))
    assert proc.returncode == 2
    assert "install first" in proc.stderr


def test_rollback_swaps_current_and_previous(tmp_path: Path, staged: tuple[Path, dict[str, str]]) -> None:
    root, env = staged
    h = lock_hash()
    proc = script("rollback.sh", env)
    assert proc.returncode == 2
    assert "no previous install" in proc.stderr
    assert script("upgrade.sh", env, "--wheel", str(wheel(tmp_path, "0.2.0"))).returncode == 0
    proc = script("rollback.sh", env)
    assert proc.returncode == 0, proc.stderr
    assert links(root) == (f"venvs/0.1.0-{h}", f"venvs/0.2.0-{h}")
    assert "rolled back from 0.2.0" in proc.stdout
    assert script("rollback.sh", env).returncode == 0  # and forward again
    assert links(root) == (f"venvs/0.2.0-{h}", f"venvs/0.1.0-{h}")


def test_scripts_are_valid_bash_and_the_unit_runs_current() -> None:
    for name in ("install.sh", "upgrade.sh", "rollback.sh", "venv.sh"):
        subprocess.run(["bash", "-n", str(DEPLOY / name)], check=True)
    (line,) = [ln for ln in (DEPLOY / "ebplan.service").read_text().splitlines() if ln.startswith("ExecStart=")]
    assert line.startswith("ExecStart=/opt/ebplan/current/bin/python -P -m controller.cli ")


def test_a_process_started_through_current_keeps_its_venv(tmp_path: Path) -> None:
    """controller.cli pins sys.path to the venv's real directory: after `current` moves, a lazy
    import still comes from the venv the process started in."""
    real = tmp_path / "venvs" / "a"
    real.mkdir(parents=True)
    os.symlink("venvs/a", tmp_path / "current")
    code = (
        "import sys, controller.cli as c; sys.prefix = sys.argv[1]; sys.path.insert(0, sys.argv[1] + '/lib');"
        "c._pin_install(); print(sys.path[0])"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "current")], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert proc.stdout.strip() == f"{real}/lib"


SYSTEM_PYTHON = "/usr/bin/python3"


@pytest.mark.slow
@pytest.mark.skipif(not os.access(SYSTEM_PYTHON, os.X_OK), reason="no /usr/bin/python3")
def test_install_upgrade_rollback_real_venvs(tmp_path: Path) -> None:
    """install.sh, then upgrade.sh with a wheel of another version, then rollback.sh: each step
    leaves `current` runnable (the unit's command line imports the CLI from /)."""
    root = tmp_path / "root"
    env = dict(os.environ, DESTDIR=str(root), PYTHON=SYSTEM_PYTHON)
    build = subprocess.run(
        [str(ROOT / "scripts/build-wheel"), str(tmp_path / "dist")],
        capture_output=True,
        text=True,
        check=True,
        env=dict(os.environ, BUILD_PYTHON=sys.executable),
    )
    w = Path(build.stdout.strip())
    assert script("install.sh", env, "--wheel", str(w)).returncode == 0
    newer = tmp_path / w.name.replace(w.name.split("-")[1], "99.0.0")
    newer.write_bytes(w.read_bytes())  # the same code under another version: another venv
    proc = script("upgrade.sh", env, "--wheel", str(newer))
    assert proc.returncode == 0, proc.stderr
    cur, prev = links(root)
    assert cur.startswith("venvs/99.0.0-")
    assert prev is not None
    for _ in range(2):
        smoke = subprocess.run(
            [str(root / "opt/ebplan/current/bin/python"), "-P", "-m", "controller.cli", "--help"],
            capture_output=True,
            text=True,
            check=False,
            cwd="/",
        )
        assert smoke.returncode == 0, smoke.stderr
        assert script("rollback.sh", env).returncode == 0
    assert links(root) == (cur, prev)
