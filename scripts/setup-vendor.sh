#!/usr/bin/env bash
# Fetches MuJoCo 3.17.0's shared library (from the `mujoco` wheel on the Python package index) and the
# Gymnasium 1.4.0 task models (from the `gymnasium` wheel) into ./vendor, hash-checked.
# Idempotent: a second run with everything in place returns at once.
#
#   vendor/mujoco/lib/libmujoco.so.3.17.0   (+ libmujoco.so -> it, which mujoco-rs links against)
#   vendor/gymnasium/assets/*.xml           (the v5 task models)
#
# Cargo finds the library through .cargo/config.toml (MUJOCO_DYNAMIC_LINK_DIR) and build.rs
# writes an rpath to it into every binary, test, example and bench, so nothing needs exporting.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
vendor="$root/vendor"
stamp="$vendor/.complete-v1"

MUJOCO_VERSION=3.17.0
MUJOCO_WHEEL=mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl
MUJOCO_SHA256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874
GYM_VERSION=1.4.0
GYM_WHEEL=gymnasium-1.4.0-py3-none-any.whl
GYM_SHA256=1cb947c59e7c72d8eabb2c2274c00cd20948e69f8452a9ef4092223be24fdf0e

if [[ -f "$stamp" ]]; then
  exit 0
fi
case "$(uname -sm)" in
  "Linux x86_64") ;;
  *) echo "setup-vendor: only Linux x86_64 is supported (the pinned wheel is manylinux x86_64); got $(uname -sm)" >&2; exit 1 ;;
esac
python=${PYTHON:-python3}
command -v "$python" >/dev/null || { echo "setup-vendor: needs python3 with pip to fetch the wheels" >&2; exit 1; }

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
echo "setup-vendor: fetching mujoco==$MUJOCO_VERSION and gymnasium==$GYM_VERSION wheels from the Python package index" >&2
# Fixing the interpreter tag and platform makes pip pick the same file (and so the same hash)
# whatever Python runs this script.
"$python" -m pip download --quiet --no-deps --only-binary=:all: \
  --python-version 3.11 --implementation cp --platform manylinux_2_28_x86_64 \
  -d "$tmp" "mujoco==$MUJOCO_VERSION" "gymnasium==$GYM_VERSION"

check() {
  local file="$1" want="$2" got
  [[ -f "$tmp/$file" ]] || { echo "setup-vendor: pip did not produce $file" >&2; exit 1; }
  got="$(sha256sum "$tmp/$file" | cut -d' ' -f1)"
  [[ "$got" == "$want" ]] || { echo "setup-vendor: hash mismatch for $file: got $got, want $want" >&2; exit 1; }
}
check "$MUJOCO_WHEEL" "$MUJOCO_SHA256"
check "$GYM_WHEEL" "$GYM_SHA256"

# Wheels are zip files; Python's zipfile extracts them without needing `unzip`.
"$python" - "$tmp" "$MUJOCO_WHEEL" "$GYM_WHEEL" <<'PY'
import sys, zipfile, os
tmp, mj, gym = sys.argv[1:4]
with zipfile.ZipFile(os.path.join(tmp, mj)) as z:
    z.extract("mujoco/libmujoco.so.3.17.0", os.path.join(tmp, "mj"))
with zipfile.ZipFile(os.path.join(tmp, gym)) as z:
    for name in z.namelist():
        if name.startswith("gymnasium/envs/mujoco/assets/") and name.endswith(".xml"):
            z.extract(name, os.path.join(tmp, "gym"))
PY

rm -rf "$vendor.partial"
mkdir -p "$vendor.partial/mujoco/lib" "$vendor.partial/gymnasium"
mv "$tmp/mj/mujoco/libmujoco.so.3.17.0" "$vendor.partial/mujoco/lib/"
ln -s libmujoco.so.3.17.0 "$vendor.partial/mujoco/lib/libmujoco.so"
mv "$tmp/gym/gymnasium/envs/mujoco/assets" "$vendor.partial/gymnasium/assets"
printf 'mujoco %s %s\ngymnasium %s %s\n' "$MUJOCO_VERSION" "$MUJOCO_SHA256" "$GYM_VERSION" "$GYM_SHA256" > "$vendor.partial/.complete-v1"
rm -rf "$vendor"
mv "$vendor.partial" "$vendor"
echo "setup-vendor: installed MuJoCo $MUJOCO_VERSION and the Gymnasium $GYM_VERSION models under $vendor" >&2
