#!/usr/bin/env bash
# Measures the budget of the learning test (tests/deep_learning.rs): the `make run`
# configuration (OPAC, Table 4 with 256-unit layers and 5,000 random steps) on seeds 0-4
# for 40,000 steps, evaluated every 2,500 with 10 episodes, and prints the first step at
# which each seed's evaluation mean reached 950. Writes OUT/seed-N/ run folders (default
# results/learning-budget); about 4 minutes a seed on an idle two-vCPU machine.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/results/learning-budget}
cd "$root"
cargo build --release --quiet
for seed in 0 1 2 3 4; do
    dir=$out/seed-$seed
    [ -f "$dir/status.json" ] && grep -qs '"state":"finished"' "$dir/status.json" && continue
    target/release/opac train --env InvertedPendulum-v5 --algo opac --steps 40000 \
        --random-steps 5000 --hidden 256,256 --eval-every 2500 --eval-episodes 10 \
        --seed "$seed" --quiet --out "$dir"
done
for seed in 0 1 2 3 4; do
    first=$(awk -F, 'NR > 1 && $2 >= 950 { print $1; exit }' "$out/seed-$seed/eval.csv")
    echo "seed $seed: first evaluation >= 950 at step ${first:-none (not within 40000)}"
done
