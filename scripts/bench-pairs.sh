#!/usr/bin/env bash
# Interleaved rounds of `opac bench` over builds of the binary, on each preset and task:
#   scripts/bench-pairs.sh [--rounds N] [--steps S] NAME=BINARY NAME=BINARY ... > runs.csv
# Each round runs every build back to back (1 thread) on one configuration, so that they
# see the same machine; the CSV has one row per run: env steps/s, the ratio to the
# in-process matmul ceiling, the ceiling, heap allocations per step.
# scripts/bench-pairs-summary.py summarises it (medians, spreads, pair ratios).
set -euo pipefail
rounds=5
steps=100
while [ $# -gt 0 ]; do
  case $1 in
    --rounds) rounds=$2; shift 2 ;;
    --steps) steps=$2; shift 2 ;;
    *) break ;;
  esac
done
[ $# -ge 1 ] || { echo "usage: bench-pairs.sh [--rounds N] [--steps S] NAME=BINARY ..." >&2; exit 2; }
echo "env,algo,round,build,steps_per_s,ceiling_ratio,ceiling_gflops,allocs_per_step"
for env in Hopper-v5 Humanoid-v5; do
  for algo in opac sac td3 tadd; do
    for round in $(seq 1 "$rounds"); do
      for build in "$@"; do
        name=${build%%=*}
        bin=${build#*=}
        out=$("$bin" bench --env "$env" --algo "$algo" --steps "$steps" --threads 1 --json)
        python3 -c '
import json, sys
r = json.loads(sys.argv[1])
row = sys.argv[2:6] + [r["env_steps_per_s"], r["ceiling_ratio"], r["matmul_gflops"], r["allocations_per_step"]]
print(",".join(str(x) for x in row))
' "$out" "$env" "$algo" "$round" "$name"
      done
    done
  done
done
