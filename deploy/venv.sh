# Sourced by deploy/install.sh and deploy/upgrade.sh (not run by itself): the versioned venvs of
# /opt/ebplan and the `current` / `previous` symlinks the unit and deploy/rollback.sh use.
#
#   /opt/ebplan/venvs/<version>-<lock>/   one venv per ebplan version and requirements/runtime.lock
#                                         (<lock>: the first 12 hex digits of its sha256)
#   /opt/ebplan/current  -> venvs/<id>    what the unit runs (ExecStart=/opt/ebplan/current/bin/python)
#   /opt/ebplan/previous -> venvs/<id>    the one before, kept for deploy/rollback.sh
#
# Needs: PYTHON, DESTDIR, PREFIX (/opt/ebplan), tmp (a scratch directory), fail().

# venv_id WHEEL LOCK: "<version>-<lock hash>" of a wheel file name and a lock file
venv_id() {
  local name version
  name=$(basename "$1")
  version=${name#ebplan-}
  version=${version%%-*}
  [ -n "$version" ] && [ "$version" != "$name" ] || fail "$1: not an ebplan wheel (ebplan-VERSION-...whl)"
  echo "$version-$(sha256sum "$2" | cut -c1-12)"
}

# build_venv WHEEL LOCK ID: DESTDIR$PREFIX/venvs/ID from PYTHON with exactly LOCK (hashes, wheels
# only) and WHEEL (no deps), built beside and moved into place; its scripts, pyvenv.cfg and
# byte-code name $PREFIX/venvs/ID, so a DESTDIR-staged tree runs once moved to /.
build_venv() {
  local wheel=$1 lock=$2 id=$3 final new f
  final=$PREFIX/venvs/$id
  new=$DESTDIR$final.new
  mkdir -p "$DESTDIR$PREFIX/venvs"
  rm -rf "$new"
  "$PYTHON" -m venv "$new"
  local pip=("$new/bin/python" -m pip --quiet --disable-pip-version-check --no-input)
  "${pip[@]}" install --no-compile --require-hashes --only-binary :all: -r "$lock" || { rm -rf "$new"; return 1; }
  "${pip[@]}" install --no-compile --no-deps "$wheel" || { rm -rf "$new"; return 1; }
  # the build path appears only in bin/'s scripts (shebangs, activate) and pyvenv.cfg
  for f in "$new"/bin/* "$new/pyvenv.cfg"; do
    if [ -f "$f" ] && [ ! -L "$f" ] && grep -Iq "$new" "$f"; then sed -i "s|$new|$final|g" "$f"; fi
  done
  # byte-code compiled for the final path (the service cannot write it: ProtectSystem=strict)
  "$new/bin/python" -m compileall -q -j 0 -s "$new" -p "$final" "$new/lib" >/dev/null ||
    echo "deploy: note: some modules did not byte-compile (they are compiled when imported)" >&2
  if [ -e "$DESTDIR$final" ]; then mv "$DESTDIR$final" "$tmp/replaced-$id"; fi
  mv "$new" "$DESTDIR$final"
}

# link_target NAME: the venv id DESTDIR$PREFIX/NAME points at, or nothing
link_target() {
  local t
  t=$(readlink "$DESTDIR$PREFIX/$1" 2>/dev/null) || return 0
  basename "$t"
}

# set_link NAME ID: point DESTDIR$PREFIX/NAME at venvs/ID atomically (a new symlink renamed over it)
set_link() {
  ln -sfn "venvs/$2" "$DESTDIR$PREFIX/.$1.new"
  mv -T "$DESTDIR$PREFIX/.$1.new" "$DESTDIR$PREFIX/$1"
}

# switch_to ID: current -> ID, previous -> what current was (if it was another venv); venvs that
# are neither are removed (two are kept: the running one and the one to roll back to)
switch_to() {
  local old d
  old=$(link_target current)
  if [ -n "$old" ] && [ "$old" != "$1" ]; then set_link previous "$old"; fi
  set_link current "$1"
  local keep_prev
  keep_prev=$(link_target previous)
  for d in "$DESTDIR$PREFIX"/venvs/*/; do
    d=$(basename "$d")
    case "$d" in "$1" | "$keep_prev" | *.new) ;; *) rm -rf "${DESTDIR:?}$PREFIX/venvs/$d" ;; esac
  done
}

# restart_if_running: systemctl try-restart (a stopped unit stays stopped)
restart_if_running() {
  if [ "${run_systemctl:-1}" = 1 ] && [ -z "$DESTDIR" ]; then
    systemctl try-restart ebplan.service
  fi
}
