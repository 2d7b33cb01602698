#!/usr/bin/python3
"""Writes a templates.pkl the way VOCASET's and BIWI's were written: a dict subject -> float64 array
[V, 3], pickled by Python 2 (protocol 2, the array data as a byte string, which Python 3 reads only with
encoding="latin1"), for the tests of scripts/convert_vocaset_templates.py.

    make_templates_pkl.py OUT.pkl SUBJECT=vertices.npy [SUBJECT=vertices.npy ...]
    make_templates_pkl.py OUT.pkl --list        a list instead of a dict (a damaged file)
    make_templates_pkl.py OUT.pkl --flat S=x.npy   a subject whose array is [V, 2] (a damaged file)
Exit code 77 when numpy cannot be imported.
"""
import pickle
import struct
import sys

try:
    import numpy as np
except ImportError as e:
    print("make_templates_pkl: %s" % e)
    sys.exit(77)


class Py2Str(bytes):
    """A Python 2 str: written with the BINSTRING opcodes, which Python 3 decodes with `encoding`."""


class Py2Pickler(pickle._Pickler):  # the pure-Python pickler, whose dispatch table can be extended
    dispatch = dict(pickle._Pickler.dispatch)

    def save_py2str(self, obj):
        data = bytes(obj)
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)
        self.memoize(obj)

    dispatch[Py2Str] = save_py2str


class Py2Array:
    """Pickles like a Python 2 ndarray: numpy's reconstruct call and its state with the raw data as
    a Python 2 str."""

    def __init__(self, array):
        self.array = np.ascontiguousarray(array, dtype=np.float64)

    def __reduce__(self):
        fn, args, state = self.array.__reduce__()
        version, shape, dtype, fortran, data = state
        return fn, args, (version, shape, dtype, fortran, Py2Str(data))


def main():
    out, rest = sys.argv[1], sys.argv[2:]
    if rest == ["--list"]:
        data = [np.zeros((3, 3))]
    else:
        flat = rest and rest[0] == "--flat"
        data = {}
        for arg in rest[1:] if flat else rest:
            name, path = arg.split("=", 1)
            v = np.load(path).astype(np.float64).reshape(-1, 3)
            data[name] = Py2Array(v[:, :2] if flat else v)
    with open(out, "wb") as f:
        Py2Pickler(f, protocol=2).dump(data)


if __name__ == "__main__":
    main()
