#!/usr/bin/env bash
# The test suite: installs what it needs, then runs pytest (extra arguments go to pytest;
# `bash scripts/test.sh -m slow` runs the slow set).
set -euo pipefail
cd "$(dirname "$0")/.."
SETUP_EXTRAS=test,ray bash scripts/setup.sh
exec .venv/bin/python -m pytest "$@"
