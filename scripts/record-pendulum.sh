#!/usr/bin/env bash
# Records tests/fixtures/pendulum/gymnasium.json by hand (never in `make test`):
# Gymnasium's own Pendulum-v1 stepped with recorded actions (scripts/record_pendulum.py),
# which tests/custom_task.rs replays through the example's Rust Pendulum.
#
#   python3 -m venv /tmp/gym && /tmp/gym/bin/pip install gymnasium==1.4.0
#   PYTHON=/tmp/gym/bin/python scripts/record-pendulum.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python=${PYTHON:?the venv python with gymnasium 1.4.0 installed}
fixture=tests/fixtures/pendulum/gymnasium.json
"$python" scripts/record_pendulum.py > "$fixture.tmp"
mv "$fixture.tmp" "$fixture"
echo "recorded $fixture"
