#!/usr/bin/env bash
# Installs the Debian packages Open3D needs at run time (libusb for import; EGL and Mesa for the
# headless Visualizer the report pictures are drawn with; Vulkan for its Filament renderer), and
# Chromium, in which the tests open report.html headless, when running as root on Debian and
# they are missing. Elsewhere it only says what is missing, so a
# developer's own machine is never changed behind their back.
set -euo pipefail
packages=(libusb-1.0-0 libegl1 libegl-mesa0 libgl1-mesa-dri libvulkan1 mesa-vulkan-drivers chromium)
command -v dpkg-query >/dev/null 2>&1 || exit 0
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -ne 0 ]; then
    echo "system-deps: missing Debian packages: ${missing[*]} (run 'sudo apt-get install ${missing[*]}')" >&2
    exit 0
fi
export DEBIAN_FRONTEND=noninteractive
apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null 2>&1 \
    || { apt-get update -q >/dev/null && apt-get install -y -q --no-install-recommends "${missing[@]}" >/dev/null; }
echo "system-deps: installed ${missing[*]}"
