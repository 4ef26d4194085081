#!/usr/bin/env python3
"""Times pyulog reading PX4's sample.ulg (the file read and every topic decoded), the reference
for the criterion bench `cargo bench -p slung-proto --bench ulog_read`. Prints JSON with wall
and on-CPU (process_time) figures per read. Usage: ulog_read_pyulog.py [path] [runs]"""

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
    cpu = []
    for _ in range(runs):
        start, cpu_start = time.perf_counter(), time.process_time()
        log = pyulog.ULog(path)
        cpu.append(time.process_time() - cpu_start)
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
        # On-CPU time (user + system) per read: comparable on a loaded machine, as the
        # criterion bench's ULOG_READ_CPU_RUNS mode reports it.
        "cpu_mean_s": sum(cpu) / runs,
        "cpu_median_s": sorted(cpu)[runs // 2],
        "throughput_mib_s": size / best / (1 << 20),
    }))


if __name__ == "__main__":
    main()
