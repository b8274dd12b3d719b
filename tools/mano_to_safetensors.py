#!/usr/bin/env python3
"""Convert an official MANO pickle (MANO_RIGHT.pkl) to latentact's MANO asset.

    python3 tools/mano_to_safetensors.py MANO_RIGHT.pkl MANO_RIGHT.safetensors
    latentact mano check MANO_RIGHT.safetensors
    latentact mano lbs --mano MANO_RIGHT.safetensors --params IN --out OUT

The output is a safetensors file with MANO's own keys (SPEC section 3):
v_template (778,3), shapedirs (778,3,10), posedirs (778,3,135),
J_regressor (16,778) dense, weights (778,16), kintree_parents (16) with the
root as -1, faces (1538,3) from `f`, and hands_components (45,45) /
hands_mean (45) when present. Floats are written as f32, integers as i32.

Only the Python 3 standard library is needed: no numpy, scipy or chumpy.
The pickle (written by Python 2 with numpy, chumpy and scipy objects) is
read by an unpickler that rebuilds those objects from their pickled state
with small stand-in classes:
  - numpy arrays from `numpy.core.multiarray._reconstruct` + their state
    (shape, dtype, Fortran flag, raw bytes), also numpy 2's `numpy._core`
    names and protocol-5 `_frombuffer`;
  - chumpy objects (`chumpy.ch.Ch`, ...) from their state dict, whose `x`
    holds the wrapped array;
  - scipy sparse matrices (csc/csr/coo, old `scipy.sparse.csc` and new
    `scipy.sparse._csc` module paths) from data/indices/indptr and `_shape`.
Any other global in the pickle is refused, so the converter runs no code
from the file.
"""

import argparse
import json
import os
import pickle
import struct
import sys

# dtype "kind+size" -> struct format character.
STRUCT_CODES = {
    "f8": "d", "f4": "f", "f2": "e",
    "i8": "q", "i4": "i", "i2": "h", "i1": "b",
    "u8": "Q", "u4": "I", "u2": "H", "u1": "B",
    "b1": "?",
}
NUMPY_CORE = ("numpy.core.multiarray", "numpy._core.multiarray")
NUMPY_NUMERIC = ("numpy.core.numeric", "numpy._core.numeric")


class ConversionError(Exception):
    pass


class DType:
    """Stand-in for numpy.dtype: keeps the type code and byte order."""

    def __init__(self, spec="f8", align=False, copy=False):
        spec = str(spec)
        self.byteorder = "="
        if spec[:1] in "<>|=":
            self.byteorder, spec = spec[0], spec[1:]
        aliases = {"float64": "f8", "float32": "f4", "float16": "f2", "int64": "i8",
                   "int32": "i4", "int16": "i2", "int8": "i1", "uint64": "u8",
                   "uint32": "u4", "uint16": "u2", "uint8": "u1", "bool": "b1",
                   "d": "f8", "f": "f4", "e": "f2", "q": "i8", "l": "i8", "i": "i4",
                   "h": "i2", "b": "i1", "Q": "u8", "L": "u8", "I": "u4", "H": "u2",
                   "B": "u1", "?": "b1"}
        self.code = aliases.get(spec, spec)

    def __setstate__(self, state):
        # (version, byteorder, subarray, names, fields, elsize, alignment, flags[, metadata])
        if isinstance(state, tuple) and len(state) >= 2 and isinstance(state[1], str):
            self.byteorder = state[1]

    def struct_prefix(self):
        if self.byteorder == ">":
            return ">"
        if self.byteorder == "=":
            return "="
        return "<"

    def __repr__(self):
        return "dtype(%s%s)" % (self.byteorder, self.code)


class Array:
    """Stand-in for numpy.ndarray: shape and flat values in C order."""

    def __init__(self, shape=(), dtype=None, values=None):
        self.shape = tuple(shape)
        self.dtype = dtype or DType()
        self.values = values if values is not None else []

    def __setstate__(self, state):
        if len(state) == 5:
            _version, shape, dtype, fortran, raw = state
        elif len(state) == 4:
            shape, dtype, fortran, raw = state
        else:
            raise ConversionError("unexpected numpy array state of length %d" % len(state))
        self.shape = tuple(int(n) for n in shape)
        self.dtype = dtype if isinstance(dtype, DType) else DType(dtype)
        self.values = decode(raw, self.dtype, self.shape, bool(fortran))


def count(shape):
    n = 1
    for d in shape:
        n *= d
    return n


def decode(raw, dtype, shape, fortran):
    if isinstance(raw, list):
        raise ConversionError("object arrays (dtype %r) are not supported" % (dtype,))
    if isinstance(raw, str):  # a Python 2 str read with encoding="latin1"
        raw = raw.encode("latin-1")
    raw = bytes(raw)
    code = STRUCT_CODES.get(dtype.code)
    if code is None:
        raise ConversionError("unsupported numpy dtype %r" % (dtype,))
    n = count(shape)
    size = struct.calcsize("<" + code)
    if len(raw) != n * size:
        raise ConversionError(
            "array of shape %s and dtype %r has %d bytes, expected %d"
            % (shape, dtype, len(raw), n * size))
    values = list(struct.unpack("%s%d%s" % (dtype.struct_prefix(), n, code), raw))
    if fortran and len(shape) > 1:
        values = fortran_to_c(values, shape)
    return values


def fortran_to_c(values, shape):
    """Reorders column-major values to row-major."""
    out = [None] * len(values)
    strides_f = []
    s = 1
    for d in shape:
        strides_f.append(s)
        s *= d
    index = [0] * len(shape)
    for c in range(len(values)):
        out[c] = values[sum(i * st for i, st in zip(index, strides_f))]
        for axis in range(len(shape) - 1, -1, -1):
            index[axis] += 1
            if index[axis] < shape[axis]:
                break
            index[axis] = 0
    return out


def reconstruct(_cls, _shape, _dtype_char):
    return Array()


def scalar(dtype, raw=b""):
    return decode(raw, dtype, (), False)[0]


def frombuffer(buf, dtype, shape, order):
    return Array(shape, dtype, decode(bytes(buf), dtype, tuple(shape), order == "F"))


class ChumpyObject:
    """Stand-in for chumpy classes: keeps the pickled state dict."""

    def __setstate__(self, state):
        self.__dict__.update(state if isinstance(state, dict) else {"_state": state})

    def value(self):
        x = self.__dict__.get("x")
        if x is None:
            raise ConversionError(
                "a chumpy %s without an 'x' array: only plain chumpy arrays (Ch) can be "
                "converted" % type(self).__name__)
        return to_array(x)


class SparseMatrix:
    """Stand-in for scipy.sparse matrices: keeps the pickled state dict."""

    layout = "csc"

    def __setstate__(self, state):
        self.__dict__.update(state)

    def value(self):
        d = self.__dict__
        shape = d.get("_shape", d.get("shape"))
        if shape is None:
            raise ConversionError("a scipy sparse matrix without a shape")
        rows, cols = (int(n) for n in shape)
        dense = [0.0] * (rows * cols)
        data = to_array(d["data"]).values
        if self.layout == "coo":
            for r, c, v in zip(to_array(d["row"]).values, to_array(d["col"]).values, data):
                dense[r * cols + c] += v
        else:
            indices = to_array(d["indices"]).values
            indptr = to_array(d["indptr"]).values
            major = cols if self.layout == "csc" else rows
            for m in range(major):
                for p in range(indptr[m], indptr[m + 1]):
                    r, c = (indices[p], m) if self.layout == "csc" else (m, indices[p])
                    dense[r * cols + c] += data[p]
        return Array((rows, cols), DType("f8"), dense)


def stand_in(base, module, name, **attrs):
    return type(name, (base,), dict(attrs, __module__=module))


SAFE_BUILTINS = {"set", "frozenset", "object", "dict", "list", "tuple", "int", "float",
                 "complex", "bytearray", "bytes", "str", "bool", "slice", "range"}


class MANOUnpickler(pickle.Unpickler):
    def __init__(self, f):
        super().__init__(f, encoding="latin1")
        self.stand_ins = {}

    def find_class(self, module, name):
        if module in ("builtins", "__builtin__") and name in SAFE_BUILTINS:
            return super().find_class("builtins", name)
        if (module, name) in (("copy_reg", "_reconstructor"), ("copyreg", "_reconstructor"),
                              ("copyreg", "__newobj__"), ("_codecs", "encode")):
            return super().find_class(module, name)
        if module == "numpy" and name == "ndarray":
            return Array
        if module == "numpy" and name == "dtype":
            return DType
        if module in NUMPY_CORE and name == "_reconstruct":
            return reconstruct
        if module in NUMPY_CORE and name == "scalar":
            return scalar
        if module in NUMPY_NUMERIC and name == "_frombuffer":
            return frombuffer
        if module.split(".")[0] == "numpy" and name.startswith("dtype"):
            return DType  # numpy 2 pickles name dtype classes such as dtypes.Float64DType
        key = (module, name)
        if key not in self.stand_ins:
            if module.split(".")[0] == "chumpy":
                self.stand_ins[key] = stand_in(ChumpyObject, module, name)
            elif module.startswith("scipy.sparse") and name[:3] in ("csc", "csr", "coo"):
                self.stand_ins[key] = stand_in(SparseMatrix, module, name, layout=name[:3])
            else:
                raise ConversionError(
                    "the pickle refers to %s.%s, which is not a numpy, chumpy or scipy.sparse "
                    "object this converter knows; refusing to load it" % (module, name))
        return self.stand_ins[key]


def to_array(obj):
    if isinstance(obj, Array):
        return obj
    if isinstance(obj, (ChumpyObject, SparseMatrix)):
        return obj.value()
    if isinstance(obj, (int, float)):
        return Array((), DType("f8"), [obj])
    if isinstance(obj, (list, tuple)):
        rows = [to_array(x) for x in obj]
        inner = rows[0].shape if rows else ()
        if any(r.shape != inner for r in rows):
            raise ConversionError("ragged nested list")
        return Array((len(rows),) + inner, DType("f8"), [v for r in rows for v in r.values])
    raise ConversionError("cannot read a %s as an array" % type(obj).__name__)


def load_mano(path):
    with open(path, "rb") as f:
        try:
            model = MANOUnpickler(f).load()
        except ConversionError:
            raise
        except Exception as e:  # a truncated or foreign file
            raise ConversionError("%s is not a readable MANO pickle: %s" % (path, e))
    if not isinstance(model, dict):
        raise ConversionError("%s holds a %s, expected MANO's dict" % (path, type(model).__name__))
    return model


# (output key, pickle key, shape, dtype), in file order.
TENSORS = [
    ("v_template", "v_template", (778, 3), "F32"),
    ("shapedirs", "shapedirs", (778, 3, 10), "F32"),
    ("posedirs", "posedirs", (778, 3, 135), "F32"),
    ("J_regressor", "J_regressor", (16, 778), "F32"),
    ("weights", "weights", (778, 16), "F32"),
    ("kintree_parents", "kintree_table", (16,), "I32"),
    ("faces", "f", (1538, 3), "I32"),
]
OPTIONAL = [
    ("hands_components", "hands_components", (45, 45), "F32"),
    ("hands_mean", "hands_mean", (45,), "F32"),
]
ROOT_MARKERS = (-1, 4294967295, 18446744073709551615)


def convert(model, source):
    keys = sorted(str(k) for k in model)
    out = []
    for name, key, shape, dtype in TENSORS + OPTIONAL:
        if key not in model:
            if (name, key, shape, dtype) in OPTIONAL:
                continue
            raise ConversionError("%s: missing %r (the pickle has %s)" % (source, key, keys))
        a = to_array(model[key])
        values = a.values
        if key == "kintree_table":
            if len(a.shape) != 2 or a.shape[0] != 2:
                raise ConversionError("%s: kintree_table has shape %s, expected (2, 16)"
                                      % (source, a.shape))
            values = [-1 if int(p) in ROOT_MARKERS else int(p) for p in values[:a.shape[1]]]
            a = Array((a.shape[1],), a.dtype, values)
        if a.shape != shape:
            raise ConversionError("%s: %r has shape %s, expected %s" % (source, key, a.shape, shape))
        out.append((name, dtype, shape, values))
    return out


def safetensors_bytes(tensors, metadata):
    header = {"__metadata__": metadata}
    blobs = []
    offset = 0
    for name, dtype, shape, values in tensors:
        code = "f" if dtype == "F32" else "i"
        try:
            blob = struct.pack("<%d%s" % (len(values), code),
                               *(float(v) if code == "f" else int(v) for v in values))
        except (struct.error, OverflowError) as e:
            raise ConversionError("%s does not fit %s: %s" % (name, dtype, e))
        header[name] = {"dtype": dtype, "shape": list(shape),
                        "data_offsets": [offset, offset + len(blob)]}
        offset += len(blob)
        blobs.append(blob)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(blobs)


def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Convert an official MANO pickle (MANO_RIGHT.pkl) to latentact's "
                    "MANO safetensors asset, with the Python standard library only.")
    parser.add_argument("pickle", help="MANO_RIGHT.pkl (or MANO_LEFT.pkl)")
    parser.add_argument("out", help="output .safetensors path")
    args = parser.parse_args(argv)
    try:
        tensors = convert(load_mano(args.pickle), args.pickle)
        data = safetensors_bytes(tensors, {"format": "mano",
                                           "source": os.path.basename(args.pickle)})
    except ConversionError as e:
        print("mano_to_safetensors: error: %s" % e, file=sys.stderr)
        return 1
    tmp = "%s.tmp-%d" % (args.out, os.getpid())
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, args.out)
    for name, dtype, shape, _ in tensors:
        print("wrote %s %s %s" % (name, dtype, list(shape)))
    print("check it with: latentact mano check %s" % args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
