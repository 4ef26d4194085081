#!/usr/bin/env bash
# Installs what the aarch64 (Raspberry Pi 4/5, 64-bit OS) cross build and its qemu check need:
# Debian's cross linker and C toolchain, qemu-user, and the Rust target. Safe to run again.
set -euo pipefail

packages=(gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user)

missing=()
for pkg in "${packages[@]}"; do
  # dpkg-query says "install ok installed" only for a fully installed package.
  if [ "$(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null)" != "install ok installed" ]; then
    missing+=("$pkg")
  fi
done

if [ "${#missing[@]}" -gt 0 ]; then
  sudo=()
  if [ "$(id -u)" -ne 0 ]; then
    sudo=(sudo)
  fi
  echo "install-cross-aarch64: installing ${missing[*]}"
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

rustup target add aarch64-unknown-linux-gnu >/dev/null
echo "install-cross-aarch64: aarch64-linux-gnu-gcc, qemu-aarch64 and the Rust target are ready"
