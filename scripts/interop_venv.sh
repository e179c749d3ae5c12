#!/usr/bin/env bash
# The interop test venv: Python 3.13 with InterUSS's `interuss-monitoring` (pinned in
# tests/interop/requirements.txt, every dependency pinned in tests/interop/constraints.txt), which the
# interop test (tests/integration/test_interuss_client.py) and `make interop` run their driver in.
# A test dependency only: app/ never imports it, and the service's own Python is not touched.
#
# - finds a working Python 3.13 ($PYTHON313, python3.13 on PATH, pyenv's versions, /usr/local, /usr);
#   when none: Debian's python3.13 if the distribution has it, else `pyenv install 3.13` if pyenv is
#   there, else a one-line message and exit 1;
# - builds the venv once per pin: a stamp holds the hash of both pin files and the Python version, and
#   the venv is rebuilt only when that changes (or the venv is broken). Safe to run concurrently (flock).
#
# Venv: $INTEROP_VENV, default ${XDG_CACHE_HOME:-~/.cache}/uam-deconfliction/interop-venv (outside the
# work tree, so every clone on the machine shares it).
# Usage: interop_venv.sh   (prints the venv's python on its last line; progress goes to stderr)
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
REQ="$ROOT/tests/interop/requirements.txt"
CON="$ROOT/tests/interop/constraints.txt"
CACHE="${XDG_CACHE_HOME:-$HOME/.cache}/uam-deconfliction"
VENV="${INTEROP_VENV:-$CACHE/interop-venv}"
STAMP="$VENV/.interop-stamp"

log() { echo "interop_venv: $*" >&2; }

# A usable 3.13: runs (a pyenv shim for a version not selected does not) and can make a venv.
works() { [ -n "$1" ] && "$1" -c 'import sys, venv, ensurepip; sys.exit(sys.version_info[:2] != (3, 13))' >/dev/null 2>&1; }

find_python313() {
    local c root
    for c in "${PYTHON313:-}" "$(command -v python3.13 || true)"; do
        if works "$c"; then echo "$c"; return 0; fi
    done
    if command -v pyenv >/dev/null 2>&1; then root="$(pyenv root)"; else root="${PYENV_ROOT:-$HOME/.pyenv}"; fi
    for c in $(ls -d "$root"/versions/3.13*/bin/python3.13 2>/dev/null | sort -V -r); do
        if works "$c"; then echo "$c"; return 0; fi
    done
    for c in /usr/local/bin/python3.13 /usr/bin/python3.13; do
        if works "$c"; then echo "$c"; return 0; fi
    done
    return 1
}

install_python313() {
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        apt-get update -qq >/dev/null 2>&1 || true
        if apt-cache policy python3.13 2>/dev/null | grep -q 'Candidate: [0-9]'; then
            log "installing Debian's python3.13"
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3.13 python3.13-venv >/dev/null
            return 0
        fi
    fi
    if command -v pyenv >/dev/null 2>&1; then
        log "no Python 3.13 found and the distribution has none: pyenv install 3.13"
        pyenv install -s 3.13 >&2
        return 0
    fi
    return 1
}

PY="$(find_python313 || true)"
if [ -z "$PY" ]; then
    install_python313 || true
    PY="$(find_python313 || true)"
fi
if [ -z "$PY" ]; then
    echo "interop_venv: Python 3.13 is needed for interuss-monitoring and none was found or installable (no python3.13 package, no pyenv); install one and set PYTHON313=/path/to/python3.13" >&2
    exit 1
fi

want="$(cat "$REQ" "$CON" | sha256sum | cut -c1-16)-$("$PY" -c 'import platform; print(platform.python_version())')"
mkdir -p "$(dirname "$VENV")"
exec 9>"$VENV.lock"
flock 9

if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ] && "$VENV/bin/python" -c 'import monitoring' >/dev/null 2>&1; then
    echo "$VENV/bin/python"
    exit 0
fi

log "building $VENV with $PY ($(basename "$REQ") changed or no venv yet; about two minutes)"
rm -rf "$VENV"
"$PY" -m venv "$VENV"
if ! "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r "$REQ" -c "$CON" >"$VENV.log" 2>&1; then
    grep -v '^WARNING: Location' "$VENV.log" | tail -n 20 >&2
    log "pip install failed (full log: $VENV.log)"
    exit 1
fi
"$VENV/bin/python" -c 'from monitoring.monitorlib.clients.flight_planning.client_v1 import V1FlightPlannerClient' >&2
echo "$want" > "$STAMP"
log "ready: $VENV"
echo "$VENV/bin/python"
