#!/usr/bin/env python3
"""Small seed inputs for the fuzz targets (fuzz/fuzz_targets/*): writes
fuzz/corpus/<target>/seed-*. tools/fuzz.sh adds real files made by the
binary (a MANO asset, a dataset, a checkpoint). No dependencies."""

import json
import os
import struct
import sys


def safetensors(tensors, metadata=None):
    """tensors: list of (name, dtype, shape, bytes)."""
    header, blobs, off = {}, [], 0
    for name, dtype, shape, data in tensors:
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [off, off + len(data)]}
        blobs.append(data)
        off += len(data)
    if metadata:
        header["__metadata__"] = metadata
    h = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)


def f32(*v):
    return struct.pack(f"<{len(v)}f", *v)


FNV_OFFSET, FNV_PRIME = 0xCBF29CE484222325, 0x100000001B3


class Fnv:
    def __init__(self):
        self.h = FNV_OFFSET

    def bytes(self, b):
        for x in b:
            self.h = ((self.h ^ x) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF

    def field(self, b):
        self.bytes(struct.pack("<Q", len(b)))
        self.bytes(b)


DTYPE_DEBUG = {"F32": "F32", "F16": "F16", "BF16": "BF16", "U32": "U32", "I64": "I64"}


def checkpoint(tensors, meta):
    """A latentact-checkpoint-v2 file with its content hash (src/checkpoint.rs)."""
    meta = dict(meta)
    h = Fnv()
    for k in sorted(meta):
        h.field(k.encode())
        h.field(meta[k].encode())
    for name, dtype, shape, data in sorted(tensors):
        h.field(name.encode())
        h.field(DTYPE_DEBUG[dtype].encode())
        for d in shape:
            h.bytes(struct.pack("<Q", d))
        h.field(data)
    meta["content_fnv1a64"] = "%016x" % h.h
    return safetensors(tensors, meta)


def main(root):
    seeds = {
        "tensor_io": {
            "f32": safetensors([("x", "F32", [2, 3], f32(1, 2, 3, 4, 5, 6))]),
            "mixed": safetensors(
                [
                    ("a", "F16", [2], struct.pack("<2e", 1.0, -2.0)),
                    ("b", "I64", [2], struct.pack("<2q", -1, 7)),
                    ("c", "U8", [3], bytes([0, 1, 255])),
                    ("d", "BF16", [1], b"\x80\x3f"),
                    ("e", "F64", [1], struct.pack("<d", 0.5)),
                ]
            ),
            "empty": safetensors([]),
        },
        "checkpoint": {
            "params-and-moments": checkpoint(
                [
                    ("w", "F32", [2, 2], f32(0.1, 0.2, 0.3, 0.4)),
                    ("frozen", "F32", [1], f32(1)),
                    ("optimizer.exp_avg.w", "F32", [2, 2], f32(0, 0, 0, 0)),
                    ("optimizer.exp_avg_sq.w", "F32", [2, 2], f32(0, 0, 0, 0)),
                ],
                {
                    "format": "latentact-checkpoint-v2",
                    "param_dtype": "f32",
                    "rng_seed": "7",
                    "rng_offset": "123",
                    "step": "3",
                    "optimizer": "adamw",
                    "optimizer_step": "3",
                    "extra.model": "hctformer",
                    "extra.epoch": "1",
                },
            ),
            "f16": checkpoint(
                [("w", "F16", [2], struct.pack("<2e", 1.0, 2.0))],
                {"format": "latentact-checkpoint-v2", "step": "0"},
            ),
            "v1": safetensors(
                [("w", "F32", [1], f32(1))], {"format": "latentact-checkpoint-v1", "step": "1"}
            ),
        },
        "kernel_attrs": {
            "typical": b"axis=1\nkeepdim=true\nperm=0,2,1\ntau=0.5\nseed=3\n",
            "odd": b"a=\n=b\nc==d\nlist=1,,2\nneg=-1\nbig=99999999999999999999\n",
        },
    }
    for target, files in seeds.items():
        d = os.path.join(root, target)
        os.makedirs(d, exist_ok=True)
        for name, data in files.items():
            with open(os.path.join(d, "seed-" + name), "wb") as f:
                f.write(data)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "fuzz/corpus")
