#!/usr/bin/env bash
# Every suite: the Rust workspace's tests, then the Python package's, in a fresh venv.
# The live-view test runs @foxglove/ws-protocol under node (tests/foxglove-client).
# The Python tests drive the decswarm binary that the Rust tests' build left in
# target/debug.
set -euo pipefail
cd "$(dirname "$0")/.."

# Foxglove's own client library for the live-view test, pinned by its lock.
npm ci --prefix tests/foxglove-client --no-audit --no-fund --loglevel=error

cargo test --workspace --locked -- --test-threads=1

venv=target/python-venv
rm -rf "$venv"
python3 -m venv "$venv"
"$venv/bin/pip" install --quiet --disable-pip-version-check "./python[test]"
DECSWARM_BIN="$PWD/target/debug/decswarm" "$venv/bin/python" -m pytest -q python/tests
