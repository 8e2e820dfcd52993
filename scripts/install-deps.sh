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
  # P3P for pnp-dem's RANSAC (src/match/p3p.hpp)
  libopengv-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  # Without these Debian's libblas.so.3 is the reference BLAS (19x slower matmul in OpenCV/libtorch).
  # Both OpenBLAS builds; the OpenMP one is selected below.
  libopenblas0-pthread libopenblas0-openmp
  # independent references used by tests and benchmarks: NumPy protocol, GeographicLib and PROJ tools
  python3 python3-numpy python3-opencv geographiclib-tools proj-bin gdal-bin
  # only to test tools/convert_checkpoint.py on a real PyTorch checkpoint file
  python3-torch
)

# Selects OpenBLAS's OpenMP build for libblas/liblapack/libopenblas. libtorch runs its own kernels on
# libgomp's threads; with the pthread build OpenBLAS keeps a second pool, and after each product its
# threads spin while libgomp's run the next element-wise op, two pools on the same cores (the
# network on a 512x384 pair: 20.4 s with the pthread build, 15.0 s with the OpenMP one, bench_model).
# SKYREG_KEEP_BLAS=1 leaves the system's choice alone.
select_openmp_blas() {
  [ "${SKYREG_KEEP_BLAS:-0}" = 1 ] && return 0
  local ma dir alt want
  ma=$(gcc -print-multiarch 2>/dev/null || true)
  [ -n "$ma" ] || return 0
  dir=/usr/lib/$ma/openblas-openmp
  for alt in libblas.so.3 liblapack.so.3 libopenblas.so.0; do
    want=$dir/$alt
    [ -e "$want" ] || continue
    if [ "$(update-alternatives --query "$alt-$ma" 2>/dev/null | awk '/^Value:/{print $2}')" != "$want" ]; then
      if [ "$(id -u)" -ne 0 ] && [ -z "$SUDO" ]; then
        echo "install-deps: note: $alt is not OpenBLAS's OpenMP build, and selecting it needs root (the network runs ~1.3x slower)" >&2
        continue
      fi
      echo "install-deps: $alt -> OpenBLAS's OpenMP build ($want)"
      $SUDO update-alternatives --quiet --set "$alt-$ma" "$want" ||
        echo "install-deps: note: could not select $want (the network runs ~1.3x slower)" >&2
    fi
  done
}

SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null; then SUDO=sudo; fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  select_openmp_blas
  exit 0
fi

if [ "$(id -u)" -ne 0 ] && [ -z "$SUDO" ]; then
  echo "install-deps: need root (or sudo) to install: ${missing[*]}" >&2
  exit 1
fi
echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
select_openmp_blas
