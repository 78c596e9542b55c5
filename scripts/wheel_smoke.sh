#!/usr/bin/env bash
# Build smap's wheel, install it (with its dependencies) into a fresh virtual environment
# and use it from an empty temporary folder, far from the source tree: robot presets,
# the bundled maps, a scenario and the explorer's default map must all come from the
# installed package. Exits non-zero on the first failure.
# Measured on 2 cores shared with other jobs: 4.4 min at load 6, 9.4 min at load 16, of
# which 1.1 min CPU; the rest is disk: the install from pip's warm cache (the dependencies
# are large: pin, viser, dask, numba) and deleting the 1.6 GB venv. It prints the start-up
# and cold-start figures of the fresh install (SMAP_SMOKE_COLD=1 adds a search that
# compiles its kernels, as on a host the shipped compiled kernels do not fit;
# SMAP_SMOKE_BROWSER_PYTHON=PY times the explorer's first readout with PY's playwright).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
SRC="$PWD"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/smap-wheel-XXXXXX")"
trap 't=$SECONDS; rm -rf "$WORK"; echo "wheel smoke test: cleaned up in $((SECONDS - t)) s"' EXIT
unset PYTHONPATH
start=$SECONDS

echo "wheel smoke test: building the wheel"
"$PYTHON" -m pip wheel -q --no-deps "$SRC" -w "$WORK/dist"
WHEEL="$(ls "$WORK"/dist/smap-*.whl)"
"$PYTHON" -m venv "$WORK/venv"
echo "wheel smoke test: installing $(basename "$WHEEL") and its dependencies into a fresh venv"
if ! "$WORK/venv/bin/python" -m pip install -q --no-compile --disable-pip-version-check "$WHEEL" >"$WORK/pip.log" 2>&1; then
    grep -v "is ignored: it is neither a file nor a directory" "$WORK/pip.log" >&2
    echo "wheel smoke test: pip install failed" >&2
    exit 1
fi
BIN="$WORK/venv/bin"
export XDG_CACHE_HOME="$WORK/user-cache"  # a new user: no kernel cache of an earlier install
unset NUMBA_CACHE_DIR
mkdir "$WORK/elsewhere"
cd "$WORK/elsewhere"

echo "wheel smoke test: running from $PWD"
"$BIN/python" - "$SRC" <<'EOF'
import sys
from pathlib import Path

import smap_core
import smap_core.resources as res
src = Path(sys.argv[1]).resolve()
pkg = Path(smap_core.__file__).resolve().parent
assert src not in pkg.parents, f"smap_core was imported from the source tree: {pkg}"
for name in ("assets", "data"):
    assert res.shipped(name).is_relative_to(pkg), f"{name} not found in the installed package: {res.shipped(name)}"
import app
from app.logic.maps import default_map_path
path = default_map_path()
assert path.is_file() and path.is_relative_to(pkg), f"the explorer's default map is not in the installed package: {path}"
print(f"installed package {pkg}; the explorer's default map {path.name}")
EOF
DATA="$("$BIN/python" -c 'from smap_core.resources import shipped; print(shipped("data"))')"
echo "wheel smoke test: installed after $((SECONDS - start)) s"
# Cold start, measured on the fresh install: wall seconds of each step (uptime beside them).
timed() {
    local label="$1" t0 t1
    shift
    t0=$(date +%s.%N)
    "$@" >/dev/null
    t1=$(date +%s.%N)
    echo "wheel smoke test: $label: $("$BIN/python" -c "print(f'{$t1 - $t0:.2f}')") s (load $(cut -d' ' -f1 /proc/loadavg))"
}
"$BIN/smap" info spatial6 >/dev/null
# (pip ran with --no-compile: the first command also writes the .pyc files of what it imports.)
timed "smap info spatial6.h5, first command" "$BIN/smap" info "$DATA/spatial6.h5"
timed "smap info spatial6.h5 (start-up)" "$BIN/smap" info "$DATA/spatial6.h5"
"$BIN/smap" info "$DATA/planar3.h5" >/dev/null
if [ -n "${SMAP_SMOKE_COLD:-}" ]; then  # also a search that compiles every kernel it needs (a minute of CPU)
    timed "first tiny compute, no kernel cache at all" env NUMBA_CACHE_DIR="$WORK/cold-cache" \
        "$BIN/smap" compute planar3 --splits 2 --epsilon 0.2 --workers 1 --no-checkpoint -q --out cold.h5
fi
# The fresh install's first search, then the same search again: the compiled kernels come
# from the package (smap_core/_kernels, copied into the user cache folder, empty here).
timed "first tiny compute of the fresh install" "$BIN/smap" compute planar3 --splits 2 --epsilon 0.2 --workers 1 --no-checkpoint -q --out tiny.h5
timed "the same compute again" "$BIN/smap" compute planar3 --splits 2 --epsilon 0.2 --workers 1 --no-checkpoint -q --out tiny2.h5
"$BIN/smap" info tiny.h5 >/dev/null
# The fresh install's explorer on its default map: its start, then page open to the first
# readout shown (headless Chromium driven by a Python that has playwright, e.g. the test venv's).
if [ -n "${SMAP_SMOKE_BROWSER_PYTHON:-}" ]; then
    t0=$(date +%s.%N)
    "$BIN/smap-explorer" --host 127.0.0.1 --port 0 >explorer.log 2>&1 &
    explorer_pid=$!
    url=""
    for _ in $(seq 600); do
        url="$(grep -o 'at http://[^ ]*' explorer.log | head -1 | cut -c4-)" && [ -n "$url" ] && break
        kill -0 "$explorer_pid" 2>/dev/null || { cat explorer.log >&2; echo "wheel smoke test: the explorer exited" >&2; exit 1; }
        sleep 0.1
    done
    [ -n "$url" ] || { kill "$explorer_pid"; echo "wheel smoke test: the explorer did not start" >&2; exit 1; }
    t1=$(date +%s.%N)
    echo "wheel smoke test: the explorer serving its default map: $("$BIN/python" -c "print(f'{$t1 - $t0:.2f}')") s (load $(cut -d' ' -f1 /proc/loadavg))"
    echo "wheel smoke test: page open to the first readout: $("$SMAP_SMOKE_BROWSER_PYTHON" "$SRC/scripts/first_readout.py" "$url" --pages 3)"
    kill "$explorer_pid"
    wait "$explorer_pid" 2>/dev/null || true
fi
echo "wheel smoke test: passed in $((SECONDS - start)) s"
