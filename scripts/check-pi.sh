#!/usr/bin/env bash
# Deployment checks (issue 7): the aarch64 slungd builds and validates every example config under
# qemu-aarch64; `systemd-analyze verify` has nothing to say about the unit; prints the unit's
# `systemd-analyze security` exposure and fails if it rises above SLUNG_MAX_EXPOSURE (default 2.0).
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n--> check-pi: %s\n' "$*"; }
fail() {
  echo "check-pi: FAILED: $*" >&2
  exit 1
}

step "cross toolchain"
scripts/install-cross-aarch64.sh

step "cross build (aarch64-unknown-linux-gnu, release)"
binary="$(scripts/build-pi.sh)"
file -b "$binary" 2>/dev/null || true
run_pi() { qemu-aarch64 -L /usr/aarch64-linux-gnu "$binary" "$@"; }

work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

step "slungd --check-config under qemu-aarch64"
configs=(firmware/deploy/config/*.toml)
[ -e "${configs[0]}" ] || fail "no example configs in firmware/deploy/config"
for config in "${configs[@]}"; do
  if ! output="$(run_pi --check-config "$config" 2>&1)"; then
    fail "slungd --check-config $config: $output"
  fi
  echo "ok  $config"
done
# A broken config must be refused with the key named, or the loop above proves nothing.
sed 's/^drone_id = .*/drone_id = 9/' firmware/deploy/config/drone1.toml >"$work/bad.toml"
if output="$(run_pi --check-config "$work/bad.toml" 2>&1)"; then
  fail "slungd --check-config accepted drone_id = 9 of 3"
fi
grep -q drone_id <<<"$output" || fail "the error for drone_id = 9 does not name the key: $output"
echo "ok  a bad config is refused: $output"

# systemd-analyze checks ExecStart= and the dependencies inside --root: a throwaway root holding
# the unit, the binary and the host's system units (for sysinit.target and friends).
root="$work/root"
mkdir -p "$root/etc/systemd/system" "$root/usr/bin" "$root/usr/lib/systemd" "$root/etc/slungd"
cp -a /usr/lib/systemd/system "$root/usr/lib/systemd/"
cp firmware/deploy/slungd@.service "$root/etc/systemd/system/"
cp "$binary" "$root/usr/bin/slungd"
cp firmware/deploy/config/*.toml "$root/etc/slungd/"
unit=slungd@drone1.service

step "systemd-analyze verify $unit"
# It exits 0 on warnings, so its output is what counts: anything about our unit fails the check.
verify_output="$(systemd-analyze verify --root="$root" "$unit" 2>&1)" || fail "systemd-analyze verify: $verify_output"
if grep -i slungd <<<"$verify_output"; then
  fail "systemd-analyze verify warns about the unit (above)"
fi
[ -z "$verify_output" ] || printf 'not about our unit, ignored:\n%s\n' "$verify_output"
echo "ok  no warnings"

step "systemd-analyze security $unit"
max_exposure="${SLUNG_MAX_EXPOSURE:-2.0}"
# --threshold counts tenths of the printed 0-10 exposure.
threshold="$(awk -v e="$max_exposure" 'BEGIN { printf "%d", e * 10 }')"
security="$(systemd-analyze security --offline=true --root="$root" --no-pager --threshold="$threshold" "$unit" 2>&1)" \
  || { printf '%s\n' "$security"; fail "exposure above $max_exposure"; }
grep 'Overall exposure level' <<<"$security"

echo
echo "check-pi: all deployment checks passed"
