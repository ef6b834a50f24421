#!/usr/bin/env bash
# Upgrades ebplan on a robot PC to a new wheel and lock, keeping the previous install to roll back to.
#   sudo deploy/upgrade.sh --wheel ebplan-0.2.0-py3-none-any.whl [--lock runtime.lock]
#   DESTDIR=/tmp/root deploy/upgrade.sh --no-systemctl --wheel W   stage into a directory (tests)
#
# Builds /opt/ebplan/venvs/<version>-<lock hash> from PYTHON (default /usr/bin/python3) with exactly
# the lock (pinned, sha256-checked, wheels only; default: requirements/runtime.lock beside this
# script's tree) and the wheel (deploy/venv.sh, as deploy/install.sh does), then switches
# /opt/ebplan/current to it atomically (a new symlink renamed over the old one) and points
# /opt/ebplan/previous at the venv that was current; older venvs are removed. The unit is then
# restarted only if it was running (systemctl try-restart: a stopped service stays stopped; a
# running one — the commissioned robot between runs — comes back on the new venv). A failed build
# changes nothing: current still points at the old venv. deploy/rollback.sh switches back.
# The configuration, the unit and the run directories are not touched (see deploy/install.sh).
set -euo pipefail
self=$(cd "$(dirname "$0")" && pwd)
DESTDIR=${DESTDIR:-}
PYTHON=${PYTHON:-/usr/bin/python3}
PREFIX=/opt/ebplan
run_systemctl=1
wheel=
lock=
while [ $# -gt 0 ]; do
  case "$1" in
    --no-systemctl) run_systemctl=0 ;;
    --wheel) wheel=$(realpath -m "${2:?--wheel needs a file}"); shift ;;
    --lock) lock=$(realpath -m "${2:?--lock needs a file}"); shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
fail() { echo "deploy/upgrade.sh: $*" >&2; exit 2; }
# shellcheck source=deploy/venv.sh
. "$self/venv.sh"
[ -n "$wheel" ] || fail "--wheel FILE is required (scripts/build-wheel OUTDIR builds one)"
[ -f "$wheel" ] || fail "no wheel $wheel"
if [ -z "$lock" ]; then lock=$self/../requirements/runtime.lock; fi
[ -f "$lock" ] || fail "no lock file $lock (give --lock requirements/runtime.lock of the release)"
[ -L "$DESTDIR$PREFIX/current" ] || fail "no $PREFIX/current: install first (deploy/install.sh)"
command -v "$PYTHON" >/dev/null || fail "no interpreter $PYTHON"

tmp=$(mktemp -d "${TMPDIR:-/tmp}/ebplan-upgrade.XXXXXX")
trap 'rm -rf "$tmp"' EXIT
id=$(venv_id "$wheel" "$lock")
old=$(link_target current)
if [ "$id" = "$old" ]; then
  echo "already current: $PREFIX/venvs/$id (rebuilding it in place)"
fi
build_venv "$wheel" "$lock" "$id"
"$DESTDIR$PREFIX/venvs/$id/bin/python" -P -c 'import controller.cli' ||
  fail "the new venv cannot import controller.cli; current still points at $old"
switch_to "$id"
echo "current: $PREFIX/venvs/$id; previous: $PREFIX/venvs/$(link_target previous)"
restart_if_running
