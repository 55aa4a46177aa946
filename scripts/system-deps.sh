#!/usr/bin/env bash
# Debian packages fisherview needs at run time, installed only when missing:
# Mesa's EGL for headless rendering (moderngl), Chromium for the report test.
set -euo pipefail
need=()
have_lib() { ldconfig -p 2>/dev/null | grep -q "$1"; }
have_lib 'libEGL.so.1'        || need+=(libegl1)
have_lib 'libEGL_mesa.so.0'   || need+=(libegl-mesa0)
have_lib 'libgbm.so.1'        || need+=(libgbm1)
[ -e /usr/lib/x86_64-linux-gnu/dri/swrast_dri.so ] || [ -e /usr/lib/aarch64-linux-gnu/dri/swrast_dri.so ] \
  || ls /usr/lib/*/dri/*swrast* >/dev/null 2>&1 || need+=(libgl1-mesa-dri)
have_lib 'libGL.so.1'         || need+=(libgl1)
if [ "${FISHERVIEW_CHROMIUM:-1}" = 1 ] && ! command -v chromium >/dev/null 2>&1; then need+=(chromium); fi
if [ ${#need[@]} -eq 0 ]; then exit 0; fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "warning: missing system packages (${need[*]}) and no apt-get; rendering tests will be skipped" >&2
  exit 0
fi
SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
echo "installing Debian packages: ${need[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq || true
$SUDO apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null \
  || echo "warning: could not install ${need[*]}; features needing them will say so" >&2
