#!/usr/bin/env bash
# The test suite: installs what it needs, then runs pytest on two workers (pytest-xdist; extra
# arguments go to pytest; `bash scripts/test.sh -m slow` runs the slow set; PYTEST_WORKERS=0 runs
# in one process).
set -euo pipefail
cd "$(dirname "$0")/.."
SETUP_EXTRAS=test,ray bash scripts/setup.sh
exec .venv/bin/python -m pytest -n "${PYTEST_WORKERS:-2}" --dist loadfile "$@"
