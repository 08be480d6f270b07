#!/usr/bin/env bash
# Node.js and npm for the live-view client test (test/live_client), when missing.
# Any node >= 18 with npm will do; as root it installs Debian's, otherwise it prints the command.
set -euo pipefail
if command -v node >/dev/null && command -v npm >/dev/null; then
  exit 0
fi
cmd="apt-get install -y --no-install-recommends nodejs npm"
if [ "$(id -u)" -eq 0 ]; then
  echo "ensure_node: installing nodejs npm"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  $cmd
else
  echo "ensure_node: node/npm missing. Run as root:" >&2
  echo "  sudo apt-get update && sudo $cmd" >&2
  exit 1
fi
