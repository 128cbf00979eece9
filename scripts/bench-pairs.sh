#!/usr/bin/env bash
# Interleaved rounds of `opac bench` over builds of the binary, on each preset and task:
#   scripts/bench-pairs.sh [--rounds N] [--steps S] [--envs "E ..."] [--algos "A ..."] \
#       NAME=BINARY[:THREADS] ... > runs.csv
# Each round runs every build back to back (on THREADS threads, 1 unless given) on one
# configuration, so that they see the same machine; the CSV has one row per run: env
# steps/s, the ratio to the in-process matmul ceiling, the ceiling, heap allocations per
# step, and, above one thread, the same binary's one-thread rate timed in the same
# process, the speed-up over it, and the speed-up of the preset's widest product computed
# independently on every thread at once (the cores' own scaling, see `opac bench`).
# scripts/bench-pairs-summary.py summarises it (medians, spreads, pair ratios).
set -euo pipefail
rounds=5
steps=100
envs="Hopper-v5 Humanoid-v5"
algos="opac sac td3 tadd"
while [ $# -gt 0 ]; do
  case $1 in
    --rounds) rounds=$2; shift 2 ;;
    --steps) steps=$2; shift 2 ;;
    --envs) envs=$2; shift 2 ;;
    --algos) algos=$2; shift 2 ;;
    *) break ;;
  esac
done
[ $# -ge 1 ] || { echo "usage: bench-pairs.sh [--rounds N] [--steps S] [--envs E] [--algos A] NAME=BINARY[:THREADS] ..." >&2; exit 2; }
echo "env,algo,round,build,threads,steps_per_s,ceiling_ratio,ceiling_gflops,allocs_per_step,one_thread_steps_per_s,speedup,independent_speedup"
for env in $envs; do
  for algo in $algos; do
    for round in $(seq 1 "$rounds"); do
      for build in "$@"; do
        name=${build%%=*}
        bin=${build#*=}
        threads=1
        case $bin in *:*) threads=${bin##*:}; bin=${bin%:*} ;; esac
        out=$("$bin" bench --env "$env" --algo "$algo" --steps "$steps" --threads "$threads" --json)
        python3 -c '
import json, sys
r = json.loads(sys.argv[1])
one = r.get("one_thread") or {}
row = sys.argv[2:7] + [r["env_steps_per_s"], r["ceiling_ratio"], r["matmul_gflops"], r["allocations_per_step"],
                       one.get("env_steps_per_s", ""), one.get("speedup", ""), one.get("independent_speedup", "")]
print(",".join(str(x) for x in row))
' "$out" "$env" "$algo" "$round" "$name" "$threads"
      done
    done
  done
done
