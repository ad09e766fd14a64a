#!/usr/bin/env bash
# Installs what SAPIEN needs to render on a machine without a GPU: Mesa's lavapipe Vulkan
# driver, version >= 24.3 (Debian 12's own 22.3 is rejected by SAPIEN 3). Debian 12 ships
# a new enough Mesa in its bookworm-backports suite. Called by `make setup` only when no
# working render device was found.
set -euo pipefail

say() { printf 'spfactory setup: %s\n' "$*"; }

if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    exec sudo -n "$0" "$@"
  fi
  say "no working Vulkan render device, and installing one needs root."
  say "Ask an administrator to run: sudo $0"
  say "(it adds Debian's bookworm-backports and installs mesa-vulkan-drivers, libvulkan1, libx11-6),"
  say "or run on a machine with a GPU and its Vulkan driver. Then run 'make setup' again."
  exit 1
fi

if ! grep -qs 'bookworm' /etc/os-release; then
  say "this script knows Debian 12 (bookworm); on another system install Mesa >= 24.3"
  say "(lavapipe, package mesa-vulkan-drivers or similar) and libvulkan1, then run 'make setup' again."
  exit 1
fi

backports=/etc/apt/sources.list.d/spfactory-bookworm-backports.sources
if ! grep -rqs 'bookworm-backports' /etc/apt/sources.list /etc/apt/sources.list.d/; then
  # Same mirror and keyring as the machine's own Debian source.
  mirror=$(grep -rhs '^URIs:.*debian/\?$' /etc/apt/sources.list.d/*.sources | head -1 | awk '{print $2}')
  mirror=${mirror:-http://deb.debian.org/debian}
  say "adding apt source $backports (suite bookworm-backports from $mirror)"
  cat > "$backports" <<SRC
Types: deb
URIs: $mirror
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi
say "installing Mesa's CPU Vulkan driver from bookworm-backports (apt-get, about 1 minute)"
apt-get update -qq
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers >/dev/null
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libvulkan1 libx11-6 >/dev/null
say "done: Mesa $(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)"
