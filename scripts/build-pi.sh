#!/usr/bin/env bash
# Cross-builds slungd for the Raspberry Pi (aarch64-unknown-linux-gnu, release) and prints the binary's path.
# Needs scripts/install-cross-aarch64.sh once. Extra arguments go to cargo.
#
# SLUNG_PI_QUICK=1 builds the release profile unoptimised and without debug info, to cut the compile
# time of CI's check that the cross build links and runs under qemu. Never fly that binary.
set -euo pipefail
cd "$(dirname "$0")/.."

if [ "${SLUNG_PI_QUICK:-0}" = 1 ]; then
  export CARGO_PROFILE_RELEASE_OPT_LEVEL=0 CARGO_PROFILE_RELEASE_DEBUG=0
fi

target=aarch64-unknown-linux-gnu
cargo build --locked --release --target "$target" -p slung-firmware --bin slungd "$@" >&2

target_dir="${CARGO_TARGET_DIR:-target}"
binary="$target_dir/$target/release/slungd"
if [ ! -x "$binary" ]; then
  echo "build-pi: $binary was not built" >&2
  exit 1
fi
echo "$binary"
