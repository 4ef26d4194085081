#!/usr/bin/env python3
"""Times pyulog reading PX4's sample.ulg (the file read and every topic decoded), the reference
for the criterion bench `cargo bench -p slung-proto --bench ulog_read`. Prints JSON."""

import json
import os
import sys
import time

import pyulog

HERE = os.path.dirname(os.path.abspath(__file__))
DEFAULT = os.path.join(HERE, "..", "..", "..", "shared", "data", "px4-ulog", "sample.ulg")


def main():
    path = os.path.normpath(sys.argv[1] if len(sys.argv) > 1 else DEFAULT)
    runs = int(sys.argv[2]) if len(sys.argv) > 2 else 15
    size = os.path.getsize(path)
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        log = pyulog.ULog(path)
        times.append(time.perf_counter() - start)
    best = min(times)
    print(json.dumps({
        "tool": "pyulog",
        "version": getattr(pyulog, "__version__", "unknown"),
        "file": path,
        "bytes": size,
        "topics": len(log.data_list),
        "runs": runs,
        "best_s": best,
        "median_s": sorted(times)[len(times) // 2],
        "throughput_mib_s": size / best / (1 << 20),
    }))


if __name__ == "__main__":
    main()
