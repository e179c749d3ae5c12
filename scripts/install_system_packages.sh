#!/usr/bin/env bash
# The Debian packages the test suite needs, installed when missing (Debian 12, as root). Idempotent.
# One list for `make test` and `.ci/run`, so the two cannot drift:
#   make, git                          the build and the repository
#   postgresql, postgresql-15-postgis-3 the real PostGIS the tests run against (scripts/setup_postgis.sh starts it)
#   chromium, chromium-driver          the map page's end-to-end test (tests/e2e/test_map.py, Selenium)
#   prometheus                         promtool and the real Prometheus server (tests/integration/test_ops.py)
#   python3, python3-pip, python3-dev  only when no Python with pip is found
# Then the interop test venv (scripts/interop_venv.sh: a Python 3.13, found or installed, with InterUSS's
# interuss-monitoring pinned; cached, rebuilt only when the pin changes).
# Usage: install_system_packages.sh   (prints the Python to use on its last line)
set -euo pipefail
export DEBIAN_FRONTEND=noninteractive

PACKAGES=(make git postgresql postgresql-15-postgis-3 chromium chromium-driver prometheus)

missing=()
for pkg in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
python="$(command -v python3.11 || command -v python3 || true)"
if [ -z "$python" ] || ! "$python" -m pip --version >/dev/null 2>&1; then
    missing+=(python3 python3-pip python3-dev)
fi
if [ "${#missing[@]}" -gt 0 ]; then
    if [ "$(id -u)" != 0 ]; then
        echo "install_system_packages: missing Debian packages: ${missing[*]} (run as root to install them)" >&2
        exit 1
    fi
    echo "install_system_packages: installing ${missing[*]}" >&2
    apt-get update -qq
    apt-get install -y -qq "${missing[@]}" >/dev/null
    python="$(command -v python3.11 || command -v python3)"
fi
bash "$(dirname "$0")/interop_venv.sh" >/dev/null
echo "$python"
