#!/usr/bin/env bash
# Mutation testing of the crate's core with cargo-mutants. Not part of `make test`: a
# mutant costs one incremental build plus its tests, minutes a dozen on two cores.
#
#   scripts/mutants.sh [PART ...]     (default: every part, in the order below)
#   scripts/mutants.sh --list [PART]  the mutants of a part, without building
#   scripts/mutants.sh --iterate PART  only the mutants not caught by the part's last run
#                                      (after sharpening tests for its missed ones)
#
# Parts: each mutates its files (only the named functions, where a file holds more than
# the part is about) under the smallest feature set that builds them, and runs only the
# test targets that cover them:
#   targets   src/targets.rs                                   (no features)
#   theory    src/theory/{rule_bias,order_stats,entropy,errors}.rs  (no features)
#   tabular   src/tabular/learner.rs, value iteration in src/tabular/mdp.rs (no features)
#   engine    the engine's targets, losses and noise; the policy's log-probability (deep)
#   envs      the tasks' reward and termination terms           (mujoco)
#
# Each part writes target/mutants/PART/mutants.out/ (cargo-mutants' caught.txt,
# missed.txt, timeout.txt, unviable.txt, outcomes.json) and prints one table row per
# file: mutants, caught, missed, unviable, timed out, and the part's wall time.
# Installs cargo-mutants with `cargo install` from the Rust crate registry if missing.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
# The parts' regexes hold * and ( ): no filename expansion of them.
set -f

# The mutated copies lack the git-ignored vendor/ folder: point them at this tree's.
export MUJOCO_DYNAMIC_LINK_DIR="$root/vendor/mujoco/lib"
export LD_LIBRARY_PATH="$root/vendor/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export OPAC_ASSETS_DIR="$root/vendor/gymnasium/assets"

part_args() {
    case $1 in
    targets)
        echo "--no-default-features -f src/targets.rs -- --lib --test theory_props --test tabular_learners"
        ;;
    theory)
        echo "--no-default-features -f src/theory/rule_bias.rs -f src/theory/order_stats.rs" \
            "-f src/theory/entropy.rs -f src/theory/errors.rs -- --lib --test theory_props"
        ;;
    tabular)
        echo "--no-default-features -f src/tabular/learner.rs -f src/tabular/mdp.rs" \
            "-E mdp\\.rs.*(FiniteMdp::random|build_alias_tables|sample_|valid_actions|RewardNoise)" \
            "-- --lib --test tabular_learners --test tabular_mdp --test tabular_theorem1"
        ;;
    engine)
        echo "--no-default-features --features deep -f src/agents/engine/mod.rs -f src/agents/nets/policy.rs" \
            "-F (target|loss|add_noise|alpha|log_prob|squash|entropy)" \
            "-- --lib --test deep_targets --test deep_engine --test deep_policy"
        ;;
    envs)
        echo "--no-default-features --features mujoco -f src/envs/mujoco/tasks.rs" \
            "-F (reward|terminat|healthy|cost|contact|obs)" \
            "-- --lib --test envs_parity --test envs_api"
        ;;
    *)
        echo "mutants.sh: unknown part '$1' (targets, theory, tabular, engine, envs)" >&2
        exit 2
        ;;
    esac
}

command -v cargo-mutants >/dev/null 2>&1 || cargo install --locked cargo-mutants

if [ "${1:-}" = "--list" ]; then
    shift
    for part in "${@:-targets}"; do
        # shellcheck disable=SC2046 # the part's arguments are words by design
        cargo mutants --list $(part_args "$part" | sed 's/ -- .*//')
    done
    exit 0
fi

iterate=()
if [ "${1:-}" = "--iterate" ]; then
    iterate=(--iterate)
    shift
fi
parts=("$@")
[ ${#parts[@]} -gt 0 ] || parts=(targets theory tabular engine envs)
for part in "${parts[@]}"; do
    args=$(part_args "$part")
    out="$root/target/mutants/$part"
    mkdir -p "$out"
    # An iteration writes only what it tested; keep the earlier run's lists beside it.
    if [ ${#iterate[@]} -gt 0 ] && [ -d "$out/mutants.out" ]; then
        rm -rf "$out/previous" && cp -r "$out/mutants.out" "$out/previous"
    fi
    start=$(date +%s)
    status=0
    # -j 1: one build at a time on two cores. Missed mutants exit 2, timeouts 3: read on.
    # shellcheck disable=SC2086
    cargo mutants -j 1 --no-shuffle "${iterate[@]}" -o "$out" ${args% -- *} -- ${args#* -- } || status=$?
    case $status in 0 | 2 | 3) ;; *) echo "mutants.sh: cargo mutants failed ($status)" >&2; exit "$status" ;; esac
    seconds=$(($(date +%s) - start))
    "$root/scripts/mutants-table.py" "$out/mutants.out" "$part" "$seconds"
done
