#!/usr/bin/env bash
# Installs rdvo's dependencies from Debian's archive (idempotent), selects the OpenMP OpenBLAS,
# then configures and builds rdvo with CMake + Ninja into build/.
# Usage: bash scripts/setup.sh [--no-build]
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
cd "$here"

pkgs=(
  build-essential cmake ninja-build ccache pkg-config git
  libtorch-dev
  libopenmpi-dev openmpi-bin
  libopencv-dev
  libhdf5-dev zlib1g-dev
  libeigen3-dev
  libgflags-dev libgoogle-glog-dev
  nlohmann-json3-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  libzip-dev
  libprotobuf-dev protobuf-compiler libisal-dev python3-protobuf
  libopenblas0-openmp
  python3-torch python3-numpy python3-onnx
  strace
  iproute2  # ip netns + veth: the network-namespace MPI test (train_trainer_mpi_netns_test)
  slurm-wlm munge
)

missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  echo "setup: installing ${missing[*]}" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# Select the OpenMP OpenBLAS for libblas.so.3 / liblapack.so.3 (LibTorch otherwise runs on the
# reference BLAS at ~6 GFLOP/s; the pthread variant ignores torch::set_num_threads).
arch=$(dpkg-architecture -qDEB_HOST_MULTIARCH 2>/dev/null || echo x86_64-linux-gnu)
SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
for lib in libblas.so.3 liblapack.so.3; do
  cand=/usr/lib/$arch/openblas-openmp/$lib
  if [ -e "$cand" ]; then
    $SUDO update-alternatives --set "$lib-$arch" "$cand" >/dev/null
  fi
done

[ "${1:-}" = "--no-build" ] && exit 0

cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release
# Build jobs: RDVO_BUILD_JOBS, else one per core: on the 2-core box -j2 builds a cold clone in 778 s at a
# 2.5 GiB peak, Ninja's default -j4 in 820 s at 2.8 GiB (BENCHMARKS.md "CI time").
cmake --build build -j "${RDVO_BUILD_JOBS:-$(nproc)}"
