#!/usr/bin/env bash
# Install the Debian packages mem-maniskill needs: a CPU Vulkan driver new enough
# for SAPIEN (Mesa lavapipe >= 24.3), the Vulkan loader, libusb for open3d, ffmpeg.
# Idempotent: does nothing when everything is already present.
set -euo pipefail

need=()
mesa_ok() {
  local v
  v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true)
  [ -n "$v" ] && dpkg --compare-versions "${v#*:}" ge 24.3
}
mesa_ok || need+=(mesa-vulkan-drivers)
for p in libvulkan1 libusb-1.0-0 ffmpeg libgl1 libegl1 libglib2.0-0; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || need+=("$p")
done
[ ${#need[@]} -eq 0 ] && { echo "setup_system: all system packages present"; exit 0; }

if [ "$(id -u)" -ne 0 ]; then
  echo "setup_system: missing ${need[*]}; run as root (or install them) first" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
backports=()
if [ "$codename" = "bookworm" ]; then
  # Debian 12 ships Mesa 22.3, whose lavapipe lacks VK_KHR_external_semaphore_fd.
  src=/etc/apt/sources.list.d/bookworm-backports.sources
  if [ ! -f "$src" ]; then
    cat >"$src" <<SRC
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
  fi
  backports=(-t bookworm-backports)
fi
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${backports[@]}" mesa-vulkan-drivers libvulkan1
apt-get install -y -qq --no-install-recommends libusb-1.0-0 ffmpeg libgl1 libegl1 libglib2.0-0
mesa_ok || { echo "setup_system: mesa-vulkan-drivers is still older than 24.3" >&2; exit 1; }
echo "setup_system: installed ${need[*]}"
