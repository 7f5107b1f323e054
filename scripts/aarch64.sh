#!/usr/bin/env bash
# The numerics' batch-kernel tests compiled for aarch64 and run under QEMU's user-mode emulator, so that the
# NEON kernel is pinned bit for bit to the portable one on every CI run, on this x86-64 machine.
#
#   bash scripts/aarch64.sh [TEST FILTER ...]      (default: dynamics::batch:: uq::adaptive::batch_tests::)
#
# Everything comes from Debian's packages: `rustc-web` (a Rust compiler of its own, with the aarch64 standard
# library as `libstd-rust-web-dev:arm64`; rustup's aarch64 target would have to be downloaded from outside the
# package registries), the aarch64 linker and C library, and `qemu-user-static`. Installs what is missing
# (root: adds the arm64 architecture to dpkg). Builds into target/aarch64 with Debian's rustc (cargo is
# rustup's), so the x86-64 build cache is left alone.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(rustc-web libstd-rust-web-dev:arm64 gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user-static)
if [ ! -x /usr/bin/rustc ] || [ ! -d /usr/lib/rustlib/aarch64-unknown-linux-gnu ] \
  || ! command -v aarch64-linux-gnu-gcc >/dev/null || ! command -v qemu-aarch64-static >/dev/null; then
  echo "aarch64: installing ${packages[*]} (Debian)"
  if [ "$(id -u)" -eq 0 ]; then sudo=""; else sudo="sudo"; fi
  $sudo dpkg --add-architecture arm64
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${packages[@]}" >/dev/null
fi
/usr/bin/rustc --version

export RUSTC=/usr/bin/rustc
export CARGO_TARGET_DIR="$PWD/target/aarch64"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
# Linked statically: under QEMU 7.2 a dynamically linked test binary hangs in its first thread spawn.
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUSTFLAGS="-C target-feature=+crt-static"
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER=qemu-aarch64-static
filters=("$@")
[ ${#filters[@]} -gt 0 ] || filters=(dynamics::batch:: uq::adaptive::batch_tests::)
echo "== the numerics' tests on aarch64 (QEMU): ${filters[*]}"
cargo test --locked -p gearuq-numerics --lib --target aarch64-unknown-linux-gnu -- "${filters[@]}"
