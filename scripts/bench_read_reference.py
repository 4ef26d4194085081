"""The reference readers' throughput on the same files as `slung-hil bench-read`: pyulog for
.ulg, pymavlink for .tlog (every frame decoded, as our reader does). One JSON line per file."""
import json
import os
import sys
import time


def read_ulog(path):
    import pyulog
    log = pyulog.ULog(path)
    return sum(len(d.data["timestamp"]) for d in log.data_list)


def read_tlog(path):
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(path, dialect="common", robust_parsing=True)
    n = 0
    while conn.recv_msg() is not None:
        n += 1
    return n


def main():
    repeat = int(os.environ.get("REPEAT", "5"))
    for path in sys.argv[1:]:
        read = read_ulog if path.endswith(".ulg") else read_tlog if path.endswith(".tlog") else None
        if read is None:
            continue
        best, messages = float("inf"), 0
        for _ in range(repeat):
            start = time.perf_counter()
            messages = read(path)
            best = min(best, time.perf_counter() - start)
        size = os.path.getsize(path)
        print(json.dumps({"file": path, "bytes": size, "messages": messages, "best_s": best,
                          "mb_per_s": size / 1e6 / best}))


if __name__ == "__main__":
    main()
