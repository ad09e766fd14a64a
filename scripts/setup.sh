#!/usr/bin/env bash
# `make setup`: a virtual environment with spfactory and its packages, Debian's chromium (browser
# tests) when it is missing, and (only when SAPIEN finds no working Vulkan render device) Mesa's
# CPU renderer from Debian backports.
set -euo pipefail
python=${1:-python3}
venv=${2:-.venv}
say() { printf 'spfactory setup: %s\n' "$*"; }

if [ ! -x "$venv/bin/python" ]; then
  say "creating $venv"
  "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip install --quiet --disable-pip-version-check)
say "installing Python packages (torch CPU build, webdataset, sapien, ...)"
# torch first and pinned: an unpinned torch pulls a multi-GB CUDA build.
"${pip[@]}" torch==2.13.0
"${pip[@]}" -e ".[dev]"
# sapien last and without its declared opencv-python (it would clobber opencv-python-headless's
# cv2); its real dependencies are in pyproject.toml.
"${pip[@]}" --no-deps sapien==3.0.3
# the Stretch robot's URDFs and meshes (eval-embodied); it declares viewer packages it does not need
"${pip[@]}" --no-deps hello-robot-stretch-urdf==0.1.2

# Debian's chromium for the browser tests of `spfactory study` (Playwright drives it and never
# downloads a browser of its own); the package lists are refreshed only when the install needs it
if [ ! -x /usr/bin/chromium ]; then
  as_root=()
  [ "$(id -u)" -eq 0 ] || as_root=(sudo -n)
  apt() { "${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get "$@"; }
  packages=(install -y -qq --no-install-recommends chromium fonts-dejavu-core)
  say "installing Debian's chromium for the browser tests (apt-get, about a minute)"
  if ! apt "${packages[@]}" >/dev/null 2>&1 && ! { apt update -qq && apt "${packages[@]}" >/dev/null; }; then
    say "could not install chromium: the browser tests (tests/study) will fail. As root: apt-get install --no-install-recommends chromium"
  fi
fi

# exit 3: SAPIEN works but found no render device; anything else is a broken install
check='from spfactory.sim.render.device import RenderDeviceError, check_render_device
try:
    check_render_device()
except RenderDeviceError:
    raise SystemExit(3)'
status=0
"$venv/bin/python" -c "$check" || status=$?
if [ "$status" -eq 3 ]; then
  say "SAPIEN found no Vulkan render device; installing Mesa's CPU renderer (lavapipe)"
  scripts/install-render-device.sh
  "$venv/bin/python" -c "$check" || { say "still no render device after installing Mesa: see README, Installation"; exit 1; }
elif [ "$status" -ne 0 ]; then
  say "the Python packages are installed but SAPIEN does not import (error above); remove $venv and run make setup again"
  exit 1
fi
say "SAPIEN render device: found"
say "ready: $venv"
