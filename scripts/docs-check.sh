#!/usr/bin/env bash
# The documentation as `make test` checks it: rustdoc with warnings as errors for each
# feature set (broken intra-doc links, missing docs), of the library and the examples
# (which also makes cargo resolve the dependencies as the lints and tests do, so that the
# docs reuse their checked dependencies instead of checking them again), then as docs.rs builds it: every
# feature, `--cfg docsrs` (nightly's feature marks, through RUSTC_BOOTSTRAP on this
# stable toolchain) and DOCS_RS set, with MuJoCo pointed at an empty folder, so that the
# build proves it needs no libmujoco. The docs.rs build has a target folder of its own:
# its DOCS_RS and MUJOCO_DYNAMIC_LINK_DIR would otherwise make the next ordinary build
# re-run mujoco-rs's build script.
#
#   scripts/docs-check.sh [feature-sets|docs-rs]   (both when no part is named)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo=${CARGO:-cargo}
part=${1:-all}
case $part in
    all | feature-sets | docs-rs) ;;
    *)
        echo "docs-check: no part '$part' (feature-sets or docs-rs)" >&2
        exit 2
        ;;
esac

[ "$part" = docs-rs ] || for features in "" "--no-default-features" "--no-default-features --features experiments" \
    "--no-default-features --features deep" \
    "--no-default-features --features mujoco" "--no-default-features --features render"; do
    echo "docs-check: cargo doc --no-deps ${features:-(default features)}"
    # shellcheck disable=SC2086
    RUSTDOCFLAGS="-D warnings" "$cargo" doc --no-deps --quiet --lib --examples $features
done

[ "$part" = feature-sets ] && exit 0
no_mujoco=$(mktemp -d)
trap 'rm -rf "$no_mujoco"' EXIT
echo "docs-check: as docs.rs builds it (DOCS_RS=1, --all-features, --cfg docsrs, no MuJoCo)"
DOCS_RS=1 MUJOCO_DYNAMIC_LINK_DIR="$no_mujoco" RUSTC_BOOTSTRAP=1 \
    RUSTDOCFLAGS="--cfg docsrs -D warnings" \
    "$cargo" doc --no-deps --quiet --all-features --target-dir target/docsrs
