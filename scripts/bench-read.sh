#!/usr/bin/env bash
# Read throughput of slung's log readers against pyulog and pymavlink on the same files: the real
# PX4 logs in ../shared/data/px4-ulog and a 200 000-frame tlog written by pymavlink. Each reader
# reads each file whole, in its own process, best of REPEAT (default 5) reads. Prints one JSON
# object: per file, both throughputs and the speed-up.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/pip install --quiet --disable-pip-version-check -r .ci/requirements.txt
cargo build --release --locked -p slung-hil --quiet
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
.venv/bin/python scripts/write_bench_tlog.py "$work/telemetry.tlog" 200000
files=(../shared/data/px4-ulog/*.ulg "$work/telemetry.tlog")
target="${CARGO_TARGET_DIR:-target}"
"$target/release/slung-hil" bench-read --repeat "${REPEAT:-5}" "${files[@]}" >"$work/ours.jsonl"
REPEAT="${REPEAT:-5}" .venv/bin/python scripts/bench_read_reference.py "${files[@]}" >"$work/reference.jsonl"
.venv/bin/python - "$work/ours.jsonl" "$work/reference.jsonl" <<'PY'
import json, os, sys
ours = [json.loads(l) for l in open(sys.argv[1])]
ref = {r["file"]: r for r in map(json.loads, open(sys.argv[2]))}
rows = []
for o in ours:
    r = ref[o["file"]]
    rows.append({"file": os.path.basename(o["file"]), "format": o["format"], "bytes": o["bytes"],
                 "messages": o["messages"], "reference_messages": r["messages"],
                 "ours_s": round(o["best_s"], 5), "reference_s": round(r["best_s"], 5),
                 "reference": "pyulog" if o["format"] == "ulog" else "pymavlink",
                 "speedup": round(r["best_s"] / o["best_s"], 1)})
print(json.dumps({"read_throughput": rows}, indent=1))
PY
