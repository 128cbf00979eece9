#!/usr/bin/env bash
# Installs what headless rendering needs at run time, where it is missing: Debian's Mesa EGL
# packages (libegl1: the EGL loader; libegl-mesa0: Mesa's EGL; libgl1-mesa-dri: its
# software rasteriser, for a machine without a GPU). mujoco-rs opens libEGL.so.1 when a
# renderer is made, so building needs none of them.
#
# Quiet and quick when everything is in place. Where it cannot install (not root, no
# apt-get, apt-get failing) it says so and exits 0: building and every other test go on,
# and the rendering tests record that they skipped and why (make test's last line).
set -euo pipefail

libdir=/usr/lib/x86_64-linux-gnu
have() { [ -e "$libdir/$1" ]; }
missing=()
have libEGL.so.1 || missing+=(libegl1)
have libEGL_mesa.so.0 || missing+=(libegl-mesa0)
have dri/swrast_dri.so || have dri/kms_swrast_dri.so || missing+=(libgl1-mesa-dri)
[ ${#missing[@]} -eq 0 ] && exit 0

note() { echo "setup-render: $1; rendering (opac render, the rendering tests) will say it cannot start" >&2; exit 0; }
[ "$(id -u)" = 0 ] || note "Mesa EGL is missing (${missing[*]}) and installing it needs root"
command -v apt-get >/dev/null 2>&1 || note "Mesa EGL is missing (${missing[*]}) and there is no apt-get"
echo "setup-render: installing ${missing[*]} with apt-get (Debian's packages)"
log=/tmp/setup-render-apt.log
if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}" >"$log" 2>&1; then
    DEBIAN_FRONTEND=noninteractive apt-get update -q >>"$log" 2>&1 || true
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}" >>"$log" 2>&1 ||
        note "apt-get could not install ${missing[*]} (see $log)"
fi
