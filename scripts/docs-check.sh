#!/usr/bin/env bash
# The documentation as `make test` checks it: rustdoc with warnings as errors for each
# feature set (broken intra-doc links, missing docs), of the library and the examples
# (which also makes cargo resolve the dependencies as the lints and tests do, so that the
# docs reuse their checked dependencies instead of checking them again), then as docs.rs builds it: every
# feature, `--cfg docsrs` (nightly's feature marks, through RUSTC_BOOTSTRAP given to
# rustdoc alone on this stable toolchain) and DOCS_RS set, with MuJoCo pointed at an empty
# folder, so that the build proves it needs no libmujoco. It shares the target folder:
# with --no-deps rustdoc documents this crate only, and RUSTC_BOOTSTRAP stays out of the
# rustc runs, whose dependencies' build scripts (proc-macro2's, anyhow's) would re-run on
# it; only mujoco-rs's build script and this crate's see DOCS_RS, and re-run for the next
# ordinary build.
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
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
no_mujoco=$scratch/no-mujoco
mkdir "$no_mujoco"
rustdoc=$scratch/rustdoc
printf '#!/bin/sh\nRUSTC_BOOTSTRAP=1 exec %s "$@"\n' "$(rustup which rustdoc 2> /dev/null || command -v rustdoc)" > "$rustdoc"
chmod +x "$rustdoc"
echo "docs-check: as docs.rs builds it (DOCS_RS=1, --all-features, --cfg docsrs, no MuJoCo)"
DOCS_RS=1 MUJOCO_DYNAMIC_LINK_DIR="$no_mujoco" RUSTDOC="$rustdoc" \
    RUSTDOCFLAGS="--cfg docsrs -D warnings" \
    "$cargo" doc --no-deps --quiet --all-features
