#!/usr/bin/env bash
# Install the project with its test extra into the current Python, then run the tests.
# The README's test command and CI (.ci/run) both call this script, so they cannot drift.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
"$PYTHON" -m pip install --quiet --disable-pip-version-check -e '.[test]'
exec "$PYTHON" -m pytest -q "$@"
