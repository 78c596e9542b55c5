#!/usr/bin/env bash
# Install smap with its test extras into .venv and run the test suite.
# On a fresh Debian/Ubuntu machine run as root, it also installs Chromium for the
# browser tests (apt-get); elsewhere install a `chromium` binary yourself.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing chromium for the browser tests (apt-get)"
    apt-get update -qq >/dev/null
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
fi
PYTHON="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[test]"
# Two test processes (pytest-xdist), each test file in one of them (its module fixtures, a
# browser or an explorer, are made once): the suite's wall time about halves on 2 cores.
# SMAP_TEST_WORKERS=0 runs it in one process.
exec .venv/bin/python -m pytest -n "${SMAP_TEST_WORKERS:-2}" --dist loadfile "$@"
