#!/usr/bin/env bash
# The main job: installs what it needs, then runs the demo (no network, no API key).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/ms-graspcorrect-demo "$@"
