#!/usr/bin/env bash
# Interleaved pairs of SBX's SAC in OPAC's configuration (scripts/sbx_throughput.py) and
# `opac bench` for OPAC, on Hopper-v5:
#   scripts/sbx-pairs.sh [--defaults] OPAC_BINARY [ROUNDS] > sbx-pairs.csv
# Both pinned to one CPU and one thread, or, with --defaults, each at its own default
# threads on every CPU (XLA's defaults; `opac bench` without --threads).
set -euo pipefail
defaults=false
if [ "${1:-}" = "--defaults" ]; then
  defaults=true
  shift
fi
opac=${1:?usage: sbx-pairs.sh [--defaults] OPAC_BINARY [ROUNDS]}
rounds=${2:-5}
here=$(cd "$(dirname "$0")" && pwd)
if $defaults; then
  pin=()
  sbx_flags=(--all-threads)
  opac_flags=()
else
  pin=(taskset -c 0)
  sbx_flags=()
  opac_flags=(--threads 1)
fi
echo "round,impl,steps_per_s"
for round in $(seq 1 "$rounds"); do
  sbx=$("${pin[@]}" python3 "$here/sbx_throughput.py" --steps 200 --seed "$round" "${sbx_flags[@]}" | tail -1)
  echo "$round,sbx,$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["env_steps_per_s"])' "$sbx")"
  ours=$("${pin[@]}" "$opac" bench --env Hopper-v5 --algo opac --steps 100 "${opac_flags[@]}" --seed "$round" --json)
  echo "$round,opac,$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["env_steps_per_s"])' "$ours")"
done
