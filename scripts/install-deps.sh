#!/usr/bin/env bash
# Installs every Debian package skyreg needs (build, tests, benchmarks). Idempotent: when every
# package is already installed it exits at once without touching apt. Run as root (or via sudo).
set -euo pipefail

PACKAGES=(
  # toolchain
  build-essential cmake pkg-config
  # libraries named in DESIGN.md
  libopencv-dev libgdal-dev libproj-dev libgeographiclib-dev libeigen3-dev
  libcli11-dev nlohmann-json3-dev libzip-dev zlib1g-dev libdeflate-dev
  # drone photos' EXIF and XMP (GPS, gimbal angles, focal length)
  libexiv2-dev
  libtorch-dev
  # headers of the Gloo collectives behind libtorch's c10d process groups (data-parallel training)
  libgloo-dev
  libembree-dev libcgal-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  # Without this Debian's libblas.so.3 is the reference BLAS (19x slower matmul in OpenCV/libtorch).
  libopenblas0-pthread
  # independent references used by tests and benchmarks: NumPy protocol, GeographicLib and PROJ tools
  python3 python3-numpy python3-opencv geographiclib-tools proj-bin gdal-bin
  # only to test tools/convert_checkpoint.py on a real PyTorch checkpoint file
  python3-torch
)

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps: need root (or sudo) to install: ${missing[*]}" >&2; exit 1; }
  SUDO=sudo
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
