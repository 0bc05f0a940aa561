#!/usr/bin/env bash
# Creates (idempotently) the Python virtual environment the interop tests use and prints its
# interpreter's path as the last line of stdout.
#
#   scripts/interop-venv.sh                 # venv in target/interop-venv
#   POCO_INTEROP_VENV=DIR scripts/interop-venv.sh
#   export POCO_PYTHON="$(scripts/interop-venv.sh | tail -n 1)"
#
# Installs exactly scripts/interop-requirements.txt (every package pinned, wheels only). A venv
# whose stamp matches the requirements file is reused as it is (no network); otherwise it is
# rebuilt. Safe to run from several processes at once: they take an exclusive lock (flock, or a
# lock directory where flock is missing) and the later ones find the venv ready.
# Needs python3 (>= 3.9) with the venv module, and the package registry on the first run.
set -euo pipefail

root="$(cd "$(dirname "$0")/.." && pwd)"
venv="${POCO_INTEROP_VENV:-$root/target/interop-venv}"
requirements="$root/scripts/interop-requirements.txt"
python="${POCO_INTEROP_BASE_PYTHON:-python3}"

mkdir -p "$(dirname "$venv")"
lock="$venv.lock"

stamp_of() { cksum <"$requirements" | tr -d ' \t'; }

ready() { [ -x "$venv/bin/python" ] && [ -f "$venv/.poco-stamp" ] && [ "$(cat "$venv/.poco-stamp")" = "$(stamp_of)" ]; }

build() {
    if ready; then
        return 0
    fi
    if ! command -v "$python" >/dev/null 2>&1; then
        echo "interop-venv: no '$python' on PATH: install Python 3 (with venv and pip)," \
            "set POCO_PYTHON to an interpreter with the packages of $requirements," \
            "or set POCO_SKIP_INTEROP=1 to skip the interop tests" >&2
        return 1
    fi
    echo "interop-venv: creating $venv" >&2
    rm -rf "$venv"
    "$python" -m venv "$venv" >&2
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-input \
        --only-binary=:all: -r "$requirements" >&2
    # Imports checked once here, so a broken install fails now, not in a test.
    "$venv/bin/python" -c 'import mcap.reader, zstandard, rosbags.rosbag2, zarr, numcodecs, numpy' >&2
    stamp_of >"$venv/.poco-stamp"
}

if command -v flock >/dev/null 2>&1; then
    exec 9>"$lock"
    flock 9
    build
else
    # No flock (macOS without util-linux): a lock directory, waited for up to 10 minutes.
    got=0
    for _ in $(seq 600); do
        if mkdir "$lock.d" 2>/dev/null; then
            got=1
            break
        fi
        sleep 1
    done
    [ "$got" = 1 ] || { echo "interop-venv: cannot take $lock.d (remove it if stale)" >&2; exit 1; }
    trap 'rmdir "$lock.d"' EXIT
    build
fi
echo "$venv/bin/python"
