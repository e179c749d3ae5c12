#!/usr/bin/env bash
# `make run`: load the demo airspace (if none is loaded yet), then run the API and one worker in the
# foreground. Ctrl-C (or SIGTERM) stops both.  Usage: run_local.sh PYTHON HOST PORT AIRSPACE
set -euo pipefail
PYTHON="$1"; HOST="$2"; PORT="$3"; AIRSPACE="$4"
# Development authentication unless told otherwise: tokens from a local dev key (a loud warning at start).
export AUTH_MODE="${AUTH_MODE:-dev}"
export USS_BASE_URL="${USS_BASE_URL:-http://$HOST:$PORT}"

if [ -f "$AIRSPACE" ]; then
    "$PYTHON" -m app import-airspace --if-empty "$AIRSPACE"
else
    echo "run: airspace file $AIRSPACE not found (set AIRSPACE=path)" >&2
    exit 2
fi

pids=()
stop() {
    trap - INT TERM EXIT
    echo "run: stopping API and worker" >&2
    for pid in "${pids[@]}"; do kill -TERM "$pid" 2>/dev/null || true; done
    wait || true
}
trap stop INT TERM EXIT

"$PYTHON" -m app worker &
pids+=($!)
"$PYTHON" -m app serve --host "$HOST" --port "$PORT" --log-level warning &
pids+=($!)

for _ in $(seq 1 60); do
    if "$PYTHON" - "$HOST" "$PORT" <<'PY' 2>/dev/null; then break; fi
import sys, urllib.request
urllib.request.urlopen(f"http://{sys.argv[1]}:{sys.argv[2]}/healthz", timeout=1)
PY
    sleep 0.5
done
echo
echo "  UAM deconfliction service: http://$HOST:$PORT   (API docs: http://$HOST:$PORT/docs)"
echo "  airspace: $AIRSPACE; Ctrl-C stops the API and the worker"
if [ "$AUTH_MODE" = "dev" ]; then
    echo "  AUTH_MODE=dev: get a token with  TOKEN=\$($PYTHON -m app token --subject alice | tail -n 1)"
    echo "  and send it as  -H \"Authorization: Bearer \$TOKEN\""
fi
echo
# Stay in the foreground until a child exits or Ctrl-C arrives.
wait -n "${pids[@]}" || true
