#!/usr/bin/env bash
# The last line of `make test`: what it did not run, and why, so that a green run
# cannot hide a skipped check.
#
#   scripts/skip-line.sh SKIP_LOG TEST_OUTPUT
#
# SKIP_LOG holds one line per skipped check ("check: why"), appended by the tests
# (tests/skips/mod.rs) and by scripts/slurm-test.sh through OPAC_SKIP_LOG. TEST_OUTPUT
# is the output of the suite's `cargo test`, whose "test NAME ... ignored" lines name
# the tests left for `cargo test -- --ignored`.
set -euo pipefail
skip_log=$1
test_output=$2

skips=()
while IFS= read -r line; do
    [ -n "$line" ] && skips+=("$line")
done < <(cat "$skip_log" 2>/dev/null || true)
ignored=()
while IFS= read -r name; do
    [ -n "$name" ] && ignored+=("$name")
done < <(sed -n 's/^test \(.*\) \.\.\. ignored.*$/\1/p' "$test_output" 2>/dev/null | sort -u)

if [ ${#skips[@]} -eq 0 ]; then
    line="make test: skipped no check"
else
    joined=$(printf '%s; ' "${skips[@]}")
    line="make test: skipped ${#skips[@]} check(s): ${joined%; }"
fi
if [ ${#ignored[@]} -gt 0 ]; then
    joined=$(printf '%s, ' "${ignored[@]}")
    line="$line; ${#ignored[@]} test(s) ignored by design (cargo test -- --ignored): ${joined%, }"
fi
echo "$line"
