"""Serializes every proto/msg/*.msg type with rosbags' CDR serializer, given random values.

Prints one line per sample: TYPE PACKED_HEX CDR_HEX, where PACKED_HEX is the same values laid out
field by field with no padding (the ULog layout) and CDR_HEX is rosbags' output including its
4-byte encapsulation header. The field list comes from rosbags' own parse of the .msg file.
"""
import pathlib
import random
import struct
import sys

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

STRUCT = {"bool": "?", "uint8": "B", "char": "B", "byte": "B", "int8": "b", "uint16": "H", "int16": "h",
          "uint32": "I", "int32": "i", "uint64": "Q", "int64": "q", "float32": "f", "float64": "d"}
NUMPY = {"bool": np.bool_, "uint8": np.uint8, "char": np.uint8, "byte": np.uint8, "int8": np.int8,
         "uint16": np.uint16, "int16": np.int16, "uint32": np.uint32, "int32": np.int32,
         "uint64": np.uint64, "int64": np.int64, "float32": np.float32, "float64": np.float64}


def random_value(rng, base):
    if base == "bool":
        return rng.random() < 0.5
    if base in ("float32", "float64"):
        value = rng.uniform(-1e4, 1e4)
        return float(np.float32(value)) if base == "float32" else value
    code = STRUCT[base]
    bits = struct.calcsize(code) * 8
    if code.islower():
        return rng.randrange(-(1 << (bits - 1)), 1 << (bits - 1))
    return rng.randrange(0, 1 << bits)


def main(msg_dir, samples):
    rng = random.Random(20261213)
    store = get_typestore(Stores.EMPTY)
    paths = sorted(pathlib.Path(msg_dir).glob("*.msg"))
    for path in paths:
        store.register(get_types_from_msg(path.read_text(), f"px4_msgs/msg/{path.stem}"))
    for path in paths:
        name = f"px4_msgs/msg/{path.stem}"
        fields = get_types_from_msg(path.read_text(), name)[name][1]
        for _ in range(samples):
            values, packed = {}, b""
            for field, (node, spec) in fields:
                if node.name == "ARRAY":
                    (_, (base, _)), length = spec
                    items = [random_value(rng, base) for _ in range(length)]
                    values[field] = np.array(items, dtype=NUMPY[base])
                    packed += struct.pack("<" + STRUCT[base] * length, *items)
                else:
                    base = spec[0]
                    item = random_value(rng, base)
                    values[field] = item
                    packed += struct.pack("<" + STRUCT[base], item)
            message = store.types[name](**values)
            cdr = bytes(store.serialize_cdr(message, name))
            print(path.stem, packed.hex(), cdr.hex())


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
