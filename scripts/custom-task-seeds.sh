#!/usr/bin/env bash
# The custom-task example (examples/custom_task/) on seeds 0-4: SAC with rl-zoo3's
# Pendulum-v1 settings for 20,000 steps each, evaluated every 2,000 steps with 10
# deterministic episodes, two seeds at a time. Writes OUT/seed-N/ run folders (default
# results/custom-task/runs; finished ones are skipped, interrupted ones resume), then
# prints each seed's last evaluation and the first step at which it reached -200.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/results/custom-task/runs}
cd "$root"
cargo build --release --quiet --bin opac --example custom_task
example=target/release/examples/custom_task
mkdir -p "$out"
for seed in 0 1 2 3 4; do
    dir=$out/seed-$seed
    if ! "$root/target/release/opac" status --run "$dir" 2> /dev/null | grep -q '^finished'; then
        echo "$seed"
    fi
done | xargs -r -P "${JOBS:-2}" -I{} sh -c "'$example' 20000 {} '$out/seed-{}' > '$out/seed-{}.log' 2>&1"
for seed in 0 1 2 3 4; do
    eval=$out/seed-$seed/eval.csv
    last=$(tail -1 "$eval" | cut -d, -f1,2)
    first=$(awk -F, 'NR > 1 && $2 >= -200 { print $1; exit }' "$eval")
    echo "seed $seed: last evaluation (step, mean) $last; first mean >= -200 at step ${first:-none}"
done
