#!/usr/bin/env bash
# Install the Debian packages rovertrack needs when they are missing.
#   libusb-1.0-0  : open3d's shared library needs it to import (required)
#   python3-mrcal : JPL's own CAHVOR/CAHVORE implementation, used by the tests as an
#                   independent reference (optional: those tests skip without it)
#   chromium      : headless browser the tests use to render the HTML report (optional)
# As root, missing packages are installed with apt-get; otherwise it says what to run.
set -u
required=(libusb-1.0-0)
optional=("$@")

missing() {
  local out=()
  for p in "$@"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || out+=("$p")
  done
  echo "${out[@]:-}"
}

need_req=$(missing "${required[@]}")
need_opt=$(missing "${optional[@]}")
[ -z "$need_req$need_opt" ] && exit 0

if ! command -v apt-get >/dev/null 2>&1; then
  [ -n "$need_req" ] && { echo "rovertrack: please install the system libraries: $need_req (no apt-get here)" >&2; exit 1; }
  echo "rovertrack: optional packages not installed: $need_opt (their tests will skip)" >&2
  exit 0
fi
if [ "$(id -u)" != 0 ]; then
  [ -n "$need_req" ] && { echo "rovertrack: missing system libraries; run: sudo apt-get install -y $need_req $need_opt" >&2; exit 1; }
  echo "rovertrack: optional packages not installed (their tests skip); to add them: sudo apt-get install -y $need_opt" >&2
  exit 0
fi
echo "rovertrack: installing system packages: $need_req $need_opt"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >/dev/null || echo "rovertrack: apt-get update failed; trying the cached package lists" >&2
if [ -n "$need_req" ]; then
  apt-get install -y -qq --no-install-recommends $need_req >/dev/null || { echo "rovertrack: could not install $need_req" >&2; exit 1; }
fi
if [ -n "$need_opt" ]; then
  apt-get install -y -qq --no-install-recommends $need_opt >/dev/null \
    || echo "rovertrack: could not install optional $need_opt; their tests will skip" >&2
fi
exit 0
