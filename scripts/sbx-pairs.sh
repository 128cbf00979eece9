#!/usr/bin/env bash
# Interleaved pairs of SBX's SAC in OPAC's configuration (scripts/sbx_throughput.py) and
# `opac bench` for OPAC, on Hopper-v5, both pinned to one CPU and one thread:
#   scripts/sbx-pairs.sh OPAC_BINARY [ROUNDS] > sbx-pairs.csv
set -euo pipefail
opac=${1:?usage: sbx-pairs.sh OPAC_BINARY [ROUNDS]}
rounds=${2:-5}
here=$(cd "$(dirname "$0")" && pwd)
echo "round,impl,steps_per_s"
for round in $(seq 1 "$rounds"); do
  sbx=$(taskset -c 0 python3 "$here/sbx_throughput.py" --steps 200 --seed "$round" | tail -1)
  echo "$round,sbx,$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["env_steps_per_s"])' "$sbx")"
  ours=$(taskset -c 0 "$opac" bench --env Hopper-v5 --algo opac --steps 100 --threads 1 --seed "$round" --json)
  echo "$round,opac,$(python3 -c 'import json,sys; print(json.loads(sys.argv[1])["env_steps_per_s"])' "$ours")"
done
