#!/usr/bin/env bash
# Switches ebplan back to the install before the last upgrade.
#   sudo deploy/rollback.sh                         (or /opt/ebplan/rollback.sh on the robot)
#   DESTDIR=/tmp/root deploy/rollback.sh --no-systemctl
#
# /opt/ebplan/current and /opt/ebplan/previous swap (each an atomic rename of a new symlink), so a
# second rollback goes forward again. Refused when there is no previous venv. The unit is
# restarted only if it was running (systemctl try-restart). Nothing is built or removed.
set -euo pipefail
self=$(cd "$(dirname "$0")" && pwd)
DESTDIR=${DESTDIR:-}
PREFIX=/opt/ebplan
run_systemctl=1
while [ $# -gt 0 ]; do
  case "$1" in
    --no-systemctl) run_systemctl=0 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
  shift
done
fail() { echo "deploy/rollback.sh: $*" >&2; exit 2; }
# shellcheck source=deploy/venv.sh
. "$self/venv.sh"
cur=$(link_target current)
prev=$(link_target previous)
[ -n "$cur" ] || fail "no $PREFIX/current: nothing is installed"
[ -n "$prev" ] && [ -d "$DESTDIR$PREFIX/venvs/$prev" ] || fail "no previous install to roll back to (current: $cur)"
set_link current "$prev"
set_link previous "$cur"
echo "current: $PREFIX/venvs/$prev (rolled back from $cur; deploy/rollback.sh again goes forward)"
restart_if_running
