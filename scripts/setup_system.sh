#!/usr/bin/env bash
# System packages that rendering needs: Vulkan (ManiSkill/SAPIEN, even in state mode) and OSMesa/EGL
# (MuJoCo offscreen for Franka Kitchen). Debian bookworm's Mesa 22 lavapipe lacks
# descriptorBindingPartiallyBound, so Mesa comes from bookworm-backports (Mesa 25).
# Idempotent: does nothing when the libraries are already present.
# Chromium, which only `make screenshots` needs (scripts/screenshot_rrd.py), is not installed here: it is
# opt-in, `sudo apt-get install -y chromium` (docs/recordings.md).
set -euo pipefail

have_pkgs() {
    dpkg-query -W -f='${Status} ${Version}\n' mesa-vulkan-drivers 2>/dev/null | grep -q "install ok installed 25" &&
    dpkg-query -W -f='${Status}\n' libosmesa6 libvulkan1 libegl1 2>/dev/null | grep -vc "install ok installed" | grep -q '^0$'
}

if have_pkgs; then exit 0; fi

if [ ! -f /etc/debian_version ] || ! command -v apt-get >/dev/null; then
    echo "lavaman-rl: not a Debian system. For ManiSkill and Franka Kitchen rendering install:" >&2
    echo "  a Vulkan driver with descriptorBindingPartiallyBound (Mesa >= 23 lavapipe or a GPU driver)," >&2
    echo "  the Vulkan loader (libvulkan1), OSMesa (libosmesa6) and EGL (libegl1)." >&2
    exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then SUDO="sudo"; else
        echo "lavaman-rl: need root to install mesa-vulkan-drivers (backports), libosmesa6, libvulkan1, libegl1" >&2
        exit 0
    fi
fi

codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
src=/etc/apt/sources.list.d/debian.sources
if [ "$codename" = "bookworm" ] && [ -f "$src" ] && ! grep -q "bookworm-backports" "$src"; then
    # add the backports suite to the existing entry (same mirror), never a new address
    $SUDO sed -i '0,/^Suites: bookworm bookworm-updates/s//Suites: bookworm bookworm-updates bookworm-backports/' "$src"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
if [ "$codename" = "bookworm" ]; then
    $SUDO apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libosmesa6 >/dev/null
else
    $SUDO apt-get install -y -qq mesa-vulkan-drivers libosmesa6 >/dev/null
fi
$SUDO apt-get install -y -qq libvulkan1 libegl1 >/dev/null
echo "lavaman-rl: installed rendering system packages"
