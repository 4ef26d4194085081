#!/usr/bin/env bash
# A fuzz pass over the field-log readers (cargo-fuzz targets in hil/fuzz): each target runs for
# SECONDS (default 60), seeded with the real logs in ../shared/data where they are. Installs
# cargo-fuzz if it is missing. Runs on the stable toolchain (no sanitizer: the readers are safe
# Rust, so what is sought is panics and broken invariants). A crash leaves its input in
# hil/fuzz/artifacts/TARGET/ and exits non-zero; `cargo fuzz run TARGET FILE` (from hil/) replays it.
set -euo pipefail
seconds="${1:-60}"
cd "$(dirname "$0")/../hil"
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked --quiet
data=../../shared/data
corpus="$(mktemp -d)"
trap 'rm -rf "$corpus"' EXIT
cargo fuzz build --sanitizer none
for target in ulog tlog musls; do
  seeds=()
  case "$target" in
    ulog) [ -d "$data/px4-ulog" ] && seeds+=("$data/px4-ulog") ;;
    musls) [ -d "$data/musls" ] && seeds+=("$data/musls") ;;
    tlog) seeds+=(fuzz/seeds/tlog) ;;
  esac
  mkdir -p "$corpus/$target"
  printf '\n--> fuzz %s for %s s\n' "$target" "$seconds"
  log="$corpus/$target.log"
  if ! cargo fuzz run --sanitizer none "$target" "$corpus/$target" "${seeds[@]}" -- \
    -max_total_time="$seconds" -max_len=8192 -print_final_stats=1 >"$log" 2>&1; then
    tail -n 60 "$log"
    echo "fuzz: $target failed; its input is in hil/fuzz/artifacts/$target/" >&2
    exit 1
  fi
  grep -E '^Done|^stat::(number_of_executed_units|peak_rss_mb)' "$log"
done
