#!/usr/bin/env bash
# Debian packages GuideNav needs: Cyclone DDS 0.10 (ROS 2 / Go2 transport), Mesa for
# offscreen MuJoCo rendering, espeak-ng for spoken announcements, chromium for the review page's
# browser test (driven by Playwright through its executable_path). Skipped when already there.
set -euo pipefail
pkgs=(cyclonedds-dev cyclonedds-tools libosmesa6 libegl1 libgl1 libegl-mesa0 espeak-ng chromium)
missing=()
for p in "${pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -eq 0 ]; then exit 0; fi
if [ "$(id -u)" != 0 ]; then
  echo "install_system: missing Debian packages: ${missing[*]} (run: sudo apt-get install ${missing[*]})" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq "${missing[@]}" >/dev/null
