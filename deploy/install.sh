#!/usr/bin/env bash
# Installs ebplan on a robot PC: user, virtual environment, configuration, systemd unit, CAN link.
#   sudo deploy/install.sh                              install into / and enable the service
#   DESTDIR=/tmp/root deploy/install.sh --no-systemctl  stage into a directory (tests, packaging)
#   deploy/install.sh --wheel dist/ebplan-*.whl         install that wheel instead of building one
#
# Installs: /opt/ebplan/{venvs/<id>,current,README.md,*.sh}, /usr/local/bin/ebplan (a link to
# current/bin/ebplan: `sudo ebplan ...` works), /etc/ebplan/{config.toml,users,operator.cred},
# the unit, the can0 network file, and the sysusers/tmpfiles records.
# The venv /opt/ebplan/venvs/<version>-<lock hash> (deploy/venv.sh; /opt/ebplan/current points at
# it, the unit runs current/bin/python; deploy/upgrade.sh and deploy/rollback.sh move the link) is
# built from PYTHON (default /usr/bin/python3, Debian's: needs the python3-venv package), which the
# service user must be able to execute: an interpreter whose real path or standard library is under
# /root or /home (pyenv, conda, ~/.local; the unit's ProtectHome=yes hides those anyway) or not
# world-executable is refused. The venv gets exactly requirements/runtime.lock (pinned,
# sha256-checked, wheels only), then the ebplan wheel without dependencies. It is built beside and
# moved into place, with its scripts' paths and byte-code file names pointing at its final path, so
# a DESTDIR-staged tree runs once moved to /. /etc/ebplan/config.toml (the commented real-robot
# template deploy/config.toml: commission it, docs/commissioning.md; it may hold Zenoh credentials)
# is installed 0640 root:ebplan, never overwritten; when staging, the owner is recorded for
# systemd-tmpfiles and the user for systemd-sysusers (usr/lib/{tmpfiles,sysusers}.d/ebplan.conf),
# applied at first boot.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
DESTDIR=${DESTDIR:-}
PYTHON=${PYTHON:-/usr/bin/python3}
PREFIX=/opt/ebplan  # the unit's paths; DESTDIR only stages
run_systemctl=1
wheel=
while [ $# -gt 0 ]; do
  case "$1" in
    --no-systemctl) run_systemctl=0 ;;
    --wheel) wheel=$(realpath "${2:?--wheel needs a file}"); shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
fail() { echo "deploy/install.sh: $*" >&2; exit 2; }
# shellcheck source=deploy/venv.sh
. "$here/deploy/venv.sh"

# ---- the interpreter: one the service user can run ----------------------------------------
command -v "$PYTHON" >/dev/null || fail "no interpreter $PYTHON (set PYTHON=/usr/bin/python3.11 or similar)"
"$PYTHON" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else "ebplan needs Python >= 3.11")'
mapfile -t py_paths < <("$PYTHON" -c 'import os, sys, sysconfig
print(os.path.realpath(sys.executable)); print(os.path.realpath(sysconfig.get_path("stdlib")))')
reachable() {  # $1: a path every user must reach (world-executable, itself and each directory above)
  local p=$1
  case "$p" in
    /root | /root/* | /home | /home/*) fail "$PYTHON resolves to $p, under a home directory: the service user" \
      "(User=ebplan, ProtectHome=yes) cannot run it; use a system interpreter, e.g. PYTHON=/usr/bin/python3" ;;
  esac
  while :; do
    [ $(( 0$(stat -L -c %a "$p") & 1 )) -eq 1 ] || fail "$PYTHON resolves to ${py_paths[0]}, but $p is not" \
      "world-executable: the service user cannot run it; use a system interpreter, e.g. PYTHON=/usr/bin/python3"
    [ "$p" = / ] && break
    p=$(dirname "$p")
  done
}
for p in "${py_paths[@]}"; do reachable "$p"; done
"$PYTHON" -c 'import ensurepip, venv' 2>/dev/null || fail "$PYTHON cannot create a venv: apt-get install python3-venv"

# ---- user and group ----------------------------------------------------------------------
if [ -z "$DESTDIR" ]; then
  getent group ebplan >/dev/null || groupadd --system ebplan
  id -u ebplan >/dev/null 2>&1 ||
    useradd --system --gid ebplan --home-dir /var/lib/ebplan --shell /usr/sbin/nologin ebplan
fi

# ---- the venv: /opt/ebplan/venvs/<version>-<lock>, then current -> it (deploy/venv.sh) ----------
stage=$DESTDIR$PREFIX
mkdir -p "$stage" "$DESTDIR/etc/ebplan" "$DESTDIR/etc/systemd/system" "$DESTDIR/etc/systemd/network" \
  "$DESTDIR/usr/lib/sysusers.d" "$DESTDIR/usr/lib/tmpfiles.d"
tmp=$(mktemp -d "${TMPDIR:-/tmp}/ebplan-install.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
if [ -z "$wheel" ]; then
  wheel=$(PYTHON=$PYTHON "$here/scripts/build-wheel" "$tmp")
fi
lock=$here/requirements/runtime.lock
id=$(venv_id "$wheel" "$lock")
build_venv "$wheel" "$lock" "$id"
if [ -e "$stage/venv" ] && [ ! -L "$stage/venv" ]; then mv "$stage/venv" "$tmp/venv.old"; fi  # an older layout
switch_to "$id"
install -m 0644 "$here/README.md" "$stage/README.md"
install -m 0755 "$here/deploy/venv.sh" "$here/deploy/upgrade.sh" "$here/deploy/rollback.sh" "$stage/"
echo "installed $PREFIX/venvs/$id (current)"

# ---- configuration: 0640 root:ebplan, never overwritten ---------------------------------------
conf=$DESTDIR/etc/ebplan/config.toml
install -m 0644 "$here/deploy/ebplan.sysusers" "$DESTDIR/usr/lib/sysusers.d/ebplan.conf"
install -m 0644 "$here/deploy/ebplan.tmpfiles" "$DESTDIR/usr/lib/tmpfiles.d/ebplan.conf"
if [ ! -e "$conf" ]; then
  if [ -z "$DESTDIR" ]; then
    install -m 0640 -o root -g ebplan "$here/deploy/config.toml" "$conf"
  else  # owner root:ebplan at first boot (usr/lib/tmpfiles.d/ebplan.conf)
    install -m 0640 "$here/deploy/config.toml" "$conf"
  fi
elif [ -z "$DESTDIR" ] && [ $(( 0$(stat -c %a "$conf") & 7 )) -ne 0 ]; then
  chown root:ebplan "$conf" && chmod 0640 "$conf"  # an older install left it world-readable
  echo "kept $conf; made it 0640 root:ebplan (it may hold credentials)"
fi
# ---- the daemon's logins: one operator with a random password, never overwritten -------------
users=$DESTDIR/etc/ebplan/users cred=$DESTDIR/etc/ebplan/operator.cred
if [ ! -e "$users" ]; then
  secret=$(od -An -N18 -tx1 /dev/urandom | tr -d ' \n')
  (umask 077; printf 'operator:%s\n' "$secret" > "$users"; printf 'operator:%s\n' "$secret" > "$cred")
  chmod 0640 "$users"
  chmod 0600 "$cred"
  [ -n "$DESTDIR" ] || chown root:ebplan "$users"  # staged: root:ebplan at first boot (tmpfiles)
  echo "created ${users#"$DESTDIR"} (the daemon's logins) and ${cred#"$DESTDIR"} (the operator's: sudo ebplan ctl --credentials /etc/ebplan/operator.cred status)"
fi
install -m 0644 "$here/deploy/ebplan.service" "$DESTDIR/etc/systemd/system/ebplan.service"
install -m 0644 "$here/deploy/80-can0.network" "$DESTDIR/etc/systemd/network/80-can0.network"

# ---- `ebplan` on PATH: /usr/local/bin/ebplan -> /opt/ebplan/current/bin/ebplan ------------------
# /usr/local/bin is on every login's PATH and on sudo's secure_path (Debian's sudoers), so
# `sudo ebplan ctl ...` works; through `current`, upgrade.sh and rollback.sh move it too. A file
# there that is not a link (a pip-installed script, say) is not ours: left alone, and said.
bin_link=$DESTDIR/usr/local/bin/ebplan
mkdir -p "$DESTDIR/usr/local/bin"
if [ -L "$bin_link" ] || [ ! -e "$bin_link" ]; then
  old_target=$(readlink "$bin_link" 2>/dev/null || true)
  if [ "$old_target" != "$PREFIX/current/bin/ebplan" ]; then
    ln -sfn "$PREFIX/current/bin/ebplan" "$bin_link.new" && mv -T "$bin_link.new" "$bin_link"
    echo "linked /usr/local/bin/ebplan -> $PREFIX/current/bin/ebplan${old_target:+ (was -> $old_target)}"
  fi
else
  echo "deploy/install.sh: note: /usr/local/bin/ebplan exists and is not a link; left alone:" \
    "run $PREFIX/current/bin/ebplan, or remove it and install again" >&2
fi

if [ -z "$DESTDIR" ]; then  # the service user can run it: the interpreter, the venv, the package
  runuser -u ebplan -- "$PREFIX/current/bin/python" -P -c 'import controller.cli' ||
    fail "the ebplan user cannot run $PREFIX/current/bin/python -m controller.cli"
fi
if [ "$run_systemctl" = 1 ] && [ -z "$DESTDIR" ]; then
  systemctl daemon-reload
  systemctl enable --now systemd-networkd.service
  systemctl enable ebplan.service
  echo "installed; commission the robot (docs/commissioning.md): edit /etc/ebplan/config.toml (every TODO), then: systemctl start ebplan"
fi
