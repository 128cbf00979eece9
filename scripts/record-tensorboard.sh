#!/usr/bin/env bash
# Records tests/fixtures/tensorboard/ by hand (never in `make test`): a short OPAC run on
# PointReach-v0 with --tensorboard, stopped at step 1,000 as if killed and resumed from
# its checkpoint at 800, leaves tb/; then TensorBoard's own reader, in a throwaway venv,
# reads it (scripts/record_tensorboard.py) into read.json. tests/tensorboard.rs checks
# our reader and writer against that record.
#
#   python3 -m venv /tmp/tb && /tmp/tb/bin/pip install tensorboard==2.20.0
#   PYTHON=/tmp/tb/bin/python scripts/record-tensorboard.sh
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
fixture=tests/fixtures/tensorboard
python=${PYTHON:?the venv python with tensorboard installed}
cargo build --release --bin opac
run=$(mktemp -d)/run
trap 'rm -rf "$(dirname "$run")"' EXIT
flags=(--env PointReach-v0 --algo opac --steps 1200 --random-steps 300 --hidden 32,32
    --eval-every 400 --eval-episodes 5 --checkpoint-every 400 --log-every 100 --seed 3
    --quiet)
target/release/opac train "${flags[@]}" --out "$run" --tensorboard --stop-after 1000
target/release/opac train --resume "$run" --quiet
rm -rf "$fixture/tb"
cp -r "$run/tb" "$fixture/tb"
"$python" scripts/record_tensorboard.py "$fixture/tb" > "$fixture/read.json"
echo "recorded $fixture/tb and $fixture/read.json"
