#!/usr/bin/env bash
# Install the project with its test extra into the current Python, then run the tests.
# The README's test command and CI (.ci/run) both call this script, so they cannot drift.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
"$PYTHON" -m pip install --quiet --disable-pip-version-check -e '.[test]'
# Quantus, the peer of the faithfulness and sanity numbers (tests/explain/test_quantus_peer.py): without its
# requirements, which would add opencv-python's GUI build over opencv-python-headless (pyproject.toml says why)
"$PYTHON" -m pip install --quiet --disable-pip-version-check --no-deps 'quantus==0.6.0'
exec "$PYTHON" -m pytest -q "$@"
