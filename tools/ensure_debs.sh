#!/usr/bin/env bash
# Install the Debian packages the build and tests need, when missing (cmake: pulsatile_pump_interfaces).
# As root it runs apt-get; otherwise it prints the exact command to run and fails.
set -euo pipefail
DEBS=(gcc-avr avr-libc arduino-core-avr arduino-builder simavr libsimavr-dev libsimavrparts1 libelf-dev pkg-config make gcc g++ cmake)
missing=()
for deb in "${DEBS[@]}"; do
  dpkg-query -W -f='${Status}' "$deb" 2>/dev/null | grep -q "install ok installed" || missing+=("$deb")
done
# Node.js + npm for the live-view client test (test/live_client): any node >= 18 will do, and a
# node from elsewhere (nodesource) carries its own npm, so look for the commands, not the debs.
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then
  missing+=(nodejs npm)
fi
[ ${#missing[@]} -eq 0 ] && exit 0
cmd="apt-get install -y --no-install-recommends ${missing[*]}"
if [ "$(id -u)" -eq 0 ]; then
  echo "ensure_debs: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  $cmd
else
  echo "ensure_debs: missing Debian packages. Run as root:" >&2
  echo "  sudo apt-get update && sudo $cmd" >&2
  exit 1
fi
