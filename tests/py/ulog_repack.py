"""Reads a ULog file with pyulog and re-packs every data record from pyulog's decoded values.

Prints one line per record: TOPIC MULTI_ID HEX, records of a topic instance in log order. If pyulog
read our formats and records correctly, the bytes equal what we wrote.
"""
import sys

import numpy as np
from pyulog import ULog

DTYPES = {"int8_t": "<i1", "uint8_t": "<u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
          "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8",
          "bool": "<u1", "char": "<u1"}


def main(path):
    ulog = ULog(path)
    for data in ulog.data_list:
        columns = [np.asarray(data.data[f.field_name]).astype(DTYPES[f.type_str]) for f in data.field_data]
        for i in range(len(columns[0])):
            record = b"".join(column[i].tobytes() for column in columns)
            print(data.name, data.multi_id, record.hex())
    print("DROPOUTS", len(ulog.dropouts), sum(d.duration for d in ulog.dropouts))
    print("INFO", ulog.msg_info_dict.get("sys_name"))
    print("LOGGED", len(ulog.logged_messages))


if __name__ == "__main__":
    main(sys.argv[1])
