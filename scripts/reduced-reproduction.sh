#!/usr/bin/env bash
# The reduced reproduction committed under results/reduced/: Table 4's presets of OPAC,
# SAC, TD3 and TADD, unchanged, seeds 0, 1, 2, evaluated over 50 episodes, with Figure 2's
# bias measured on 20 replay states, 10 rollouts each:
#   InvertedPendulum-v5: 30,000 steps, evaluated every 5,000, bias every 10,000;
#   Hopper-v5:           15,000 steps, evaluated every 2,500, bias every 5,000.
# About two hours of wall-clock on two vCPUs (the OPAC runs are most of it).
#
#   scripts/reduced-reproduction.sh            (runs both sweeps, then the report)
#
# Re-running resumes the sweeps where they stopped (finished runs are skipped). Then
# copies each run's small files (config.json, eval.csv, train.csv, bias.csv; no
# checkpoints) next to the report, so every number in results/ traces to its run.
# Environment: RESULTS (default results/reduced), JOBS (default 2).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
results=${RESULTS:-results/reduced}
jobs=${JOBS:-2}

make setup
cargo build --release --bin opac
# A sweep re-runs its own executable for each run: run a copy, so that a rebuild while
# the sweeps run cannot change the binary under them.
mkdir -p runs/bin
cp target/release/opac runs/bin/opac
opac=runs/bin/opac
common=(--eval-episodes 50 --bias-states 20 --bias-episodes 10)

"$opac" sweep --algos opac,sac,td3,tadd --envs InvertedPendulum-v5 --seeds 0..3 --steps 30000 \
    --out runs/repro-ip --jobs "$jobs" -- --eval-every 5000 --bias-every 10000 "${common[@]}"
"$opac" sweep --algos opac,sac,td3,tadd --envs Hopper-v5 --seeds 0..3 --steps 15000 \
    --out runs/repro-hopper --jobs "$jobs" -- --eval-every 2500 --bias-every 5000 "${common[@]}"

"$opac" report runs/repro-ip runs/repro-hopper --out "$results/report"

for sweep in runs/repro-ip runs/repro-hopper; do
    for run in "$sweep"/*/*/seed-*; do
        dest="$results/runs/${run#runs/}"
        mkdir -p "$dest"
        for f in config.json eval.csv train.csv bias.csv; do
            if [ -f "$run/$f" ]; then cp "$run/$f" "$dest/"; fi
        done
    done
done
echo "report: $results/report/report.md"
