#!/usr/bin/python3
"""Converts VOCASET's / BIWI's templates.pkl into the per-subject arrays `format: vocaset` reads.

    /usr/bin/python3 scripts/convert_vocaset_templates.py DIR/templates.pkl [--out DIR/templates] [--force]

templates.pkl, as FaceFormer and CodeTalker ship it, is a dict subject -> neutral vertices [V, 3]
(VOCASET: V = 5023, BIWI: V = 23370), pickled by Python 2, so it is read with encoding="latin1"
(Python 2 byte strings, including numpy's array data, come back as latin-1 text numpy accepts).
Writes OUT/<subject>.npy, float32 [V, 3], one per subject (OUT defaults to templates/ beside the
pickle, the folder `data prepare` looks in), and prints a JSON summary on stdout.

Refused, with the file and the offending subject or value, exit status 1 (nothing is written):
not a pickle, not a dict, a subject name that is not a plain file name, vertices that are not
[V, 3] (or [V*3]) floating-point numbers (an integer index array, such as a masks pickle, is not
vertices), non-finite coordinates, subjects with different vertex counts, and existing files in OUT
unless --force. Each file is written to a temporary file created with an unpredictable name (never
through a link planted in OUT) and renamed into place (scripts/safe_output.py); a link already named
<subject>.npy is replaced, not followed. A pickle declaring arrays larger than itself is refused before
anything is allocated.

The pickle is read by a restricted unpickler (scripts/safe_pickle.py) that builds numpy arrays and plain
containers only: a file that names any other function (os.system, eval, ...) is refused with that name
before anything runs. --trust reads it with the unrestricted pickle.load, which runs whatever the file
says.
"""
import argparse
import io
import json
import os
import re
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import safe_output  # noqa: E402
import safe_pickle  # noqa: E402


def fail(message):
    print(f"error: {message}", file=sys.stderr)
    sys.exit(1)


def load_templates(path, trust=False):
    try:
        data = safe_pickle.load_pickle(path, encoding="latin1", trust=trust)
    except safe_pickle.LoadError as e:
        fail(f"{path}: {e}")
    if not isinstance(data, dict):
        fail(f"{path}: expected a dict subject -> vertices [V, 3], got {type(data).__name__}")
    if not data:
        fail(f"{path}: the dict has no subjects")
    return data


def as_vertices(path, subject, value):
    try:
        v = np.asarray(value)
    except (TypeError, ValueError) as e:
        fail(f"{path}: subject {subject!r}: vertices are not numbers ({e})")
    if v.dtype.kind != "f":
        what = "integers (an index array, e.g. a masks pickle?)" if v.dtype.kind in "iub" else "not numbers"
        fail(f"{path}: subject {subject!r}: vertices must be floating-point [V, 3], got {v.dtype} "
             f"shape {list(v.shape)}: {what}")
    v = v.astype(np.float64)
    if v.ndim == 1 and v.size % 3 == 0 and v.size > 0:
        v = v.reshape(-1, 3)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        fail(f"{path}: subject {subject!r}: expected vertices [V, 3], got shape {list(v.shape)}")
    bad = np.argwhere(~np.isfinite(v))
    if bad.size:
        i, c = bad[0]
        fail(f"{path}: subject {subject!r}: vertex {i} coordinate {c} is {v[i, c]} "
             f"({len(bad)} non-finite value(s))")
    return v.astype(np.float32)


def read_arrays(pkl, trust):
    """(subject -> float32 [V, 3], vertex counts) of a templates.pkl; fail()s on anything else."""
    data = load_templates(pkl, trust)
    arrays = {}
    for key, value in data.items():
        subject = key.decode("latin1") if isinstance(key, bytes) else key
        if not isinstance(subject, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", subject):
            fail(f"{pkl}: subject name {subject!r} is not a plain file name")
        arrays[subject] = as_vertices(pkl, subject, value)
    counts = sorted({a.shape[0] for a in arrays.values()})
    if len(counts) > 1:
        by = {n: [s for s, a in arrays.items() if a.shape[0] == n][:3] for n in counts}
        fail(f"{pkl}: subjects have different vertex counts: {by}")
    return arrays, counts


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pkl", help="templates.pkl (VOCASET or BIWI, as FaceFormer/CodeTalker ship it)")
    ap.add_argument("--out", help="output folder (default: templates/ beside the pickle)")
    ap.add_argument("--force", action="store_true", help="replace existing <subject>.npy files")
    ap.add_argument("--trust", action="store_true", help=safe_pickle.TRUST_HELP)
    args = ap.parse_args()
    out = args.out or os.path.join(os.path.dirname(os.path.abspath(args.pkl)), "templates")

    try:
        arrays, counts = read_arrays(args.pkl, args.trust)
    except MemoryError:
        fail(f"{args.pkl}: not enough memory for the arrays it declares")
    try:
        os.makedirs(out, exist_ok=True)
        targets = {s: os.path.join(out, s + ".npy") for s in arrays}
        existing = [t for t in targets.values() if os.path.lexists(t)]
        if existing and not args.force:
            fail(f"{existing[0]} exists ({len(existing)} of {len(targets)}); pass --force to replace")
        for t in targets.values():  # a link in the folder is replaced, never followed; a folder is refused
            safe_output.check_output(t, follow=False)
        for subject, array in sorted(arrays.items()):
            buf = io.BytesIO()
            np.save(buf, array)
            safe_output.write_output(targets[subject], buf.getvalue(), follow=False)
    except safe_output.OutputError as e:
        fail(str(e))
    except OSError as e:
        fail(f"{e.filename or out}: {e.strerror or e}")
    print(json.dumps({"templates": args.pkl, "out": out, "subjects": sorted(arrays),
                      "vertices": counts[0]}))


if __name__ == "__main__":
    main()
