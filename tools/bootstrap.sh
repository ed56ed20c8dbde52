#!/usr/bin/env bash
# Set-up for a fresh Debian 12 machine: install the Debian packages that are missing, configure
# (Release) and build everything into build/. Safe to re-run: it only does what is not done yet.
set -euo pipefail
cd "$(dirname "$0")/.."

PACKAGES=(
  build-essential cmake ccache git pkg-config
  libembree-dev libopenvdb-dev libboost-iostreams-dev libtbb-dev libopenmesh-dev libeigen3-dev
  nlohmann-json3-dev libcgal-dev libbenchmark-dev libgtest-dev libcli11-dev libpng-dev
  liboctomap-dev
  python3 python3-matplotlib
  python3-dev python3-numpy pybind11-dev python3-open3d
  slurm-wlm munge chromium
)
missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "bootstrap: installing ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

BUILD_TYPE="${BUILD_TYPE:-Release}"
if [ ! -f build/CMakeCache.txt ]; then
  cmake -S . -B build -DCMAKE_BUILD_TYPE="$BUILD_TYPE"
fi
cmake --build build -j"$(nproc)"
# OctoMap's method plugin is a target of the build above (build/plugins/libmabdi_octomap.so).
