#!/usr/bin/env python3
"""Behaviour identity of two builds: a refactor must not change a single number.

    scripts/check_behaviour.py --before BIN_A --after BIN_B [--work DIR] [--keep] [--threads 1]
                               [--new-key KEY]...

Both `phonemenet` binaries run, from this source tree's experiments/, on one thread:
  1. the tiny Table 2 (`experiment run experiments/table2.yaml --scale tiny --seeds 1`), each into its
     own folder: corpus, training of every method, evaluation, the experiment table;
  2. one fixed evaluation: `evaluate` of the *same* checkpoint (the PhonemeNet run BIN_A trained in 1)
     by both binaries, with `--diagnose`.
Then results.json and table.csv of 1, and results.json and table.csv of 2, must be identical after removing what is
allowed to differ: timing fields (keys such as seconds, *_s, *_per_s, elapsed, started), the
experiment's bookkeeping (its `experiment` plan and `training_time`) and the work folder's own path. The first difference is printed as a JSON path with both values; exit 1.
Exit 0 only when every compared file exists, parses, and matches.

--new-key KEY: a top-level key of a results.json that the change adds (a description, not a number:
the experiment's `metrics` list, say). It must be absent before and present after; it is then left
out of the comparison. Every other key is compared as above.

Use it for changes meant to be pure refactors (BIN_A built from the commit before, BIN_B after).
A change of a default or a config key is not a refactor: the two binaries then read the same YAML
differently, and this script reports the difference, as it should. Takes about 2 × 2 min here.
"""
import argparse
import csv
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

SOURCE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMING_KEY = re.compile(r"(^|_)(seconds|second|secs|elapsed|wall|timing|timings|started|finished|"
                        r"date|timestamp|eta)($|_)|(_s|_ms|_per_s)$", re.IGNORECASE)
# Bookkeeping of where and how long, not behaviour: the experiment's plan (paths, calibration
# timings, checksums of configs that hold the output paths) and its training times. Every metric,
# interval, test and per-utterance value stays compared.
IGNORED_KEYS = {"experiment", "training_time", "config_checksum"}


def fail(msg):
    print("check_behaviour: " + msg, file=sys.stderr)
    sys.exit(1)


def run(cmd, log):
    with open(log, "ab") as f:
        f.write(("$ " + " ".join(cmd) + "\n").encode())
        f.flush()
        rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT, cwd=SOURCE)
    if rc != 0:
        fail("%s exited %d (log: %s)" % (" ".join(cmd), rc, log))


def replace_roots(text, roots):
    for r in roots:
        text = text.replace(r, "<WORK>")
    return text


def normalise(value, roots):
    """value with timing keys removed and the two work folders' paths replaced by <WORK>."""
    if isinstance(value, dict):
        return {k: normalise(v, roots) for k, v in value.items()
                if not TIMING_KEY.search(k) and k not in IGNORED_KEYS}
    if isinstance(value, list):
        return [normalise(v, roots) for v in value]
    if isinstance(value, str):
        return replace_roots(value, roots)
    return value


def first_difference(a, b, path="$"):
    if type(a) is not type(b):
        return path, a, b
    if isinstance(a, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                return path + "." + k, a.get(k, "<absent>"), b.get(k, "<absent>")
            d = first_difference(a[k], b[k], path + "." + k)
            if d:
                return d
        return None
    if isinstance(a, list):
        if len(a) != len(b):
            return path + ".length", len(a), len(b)
        for i, (x, y) in enumerate(zip(a, b)):
            d = first_difference(x, y, "%s[%d]" % (path, i))
            if d:
                return d
        return None
    return None if a == b else (path, a, b)


def load_json(path, roots):
    try:
        with open(path) as f:
            return normalise(json.load(f), roots)
    except (OSError, ValueError) as e:
        fail("%s: %s" % (path, e))


def load_csv(path, roots):
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        fail("%s: %s" % (path, e))
    if not rows:
        fail("%s: empty" % path)
    # Drop timing columns by header, the same rule as the JSON keys.
    keep = [i for i, h in enumerate(rows[0]) if not TIMING_KEY.search(h.strip().replace(" ", "_"))]
    return [[replace_roots(r[i], roots) for i in keep if i < len(r)] for r in rows]


def compare(what, a, b, failures):
    d = first_difference(a, b)
    if d:
        failures.append("%s differs at %s: before %s, after %s" % (what, d[0], json.dumps(d[1])[:200],
                                                                    json.dumps(d[2])[:200]))
    else:
        print("check_behaviour: %s identical" % what)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", required=True, help="phonemenet binary of the base commit")
    ap.add_argument("--after", required=True, help="phonemenet binary of the change")
    ap.add_argument("--work", help="folder for both runs (default: a new temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--new-key", action="append", default=[],
                    help="top-level results.json key the change adds (absent before, present after)")
    a = ap.parse_args()
    bins = {}
    for name in ("before", "after"):
        b = os.path.abspath(getattr(a, name))
        if not (os.path.isfile(b) and os.access(b, os.X_OK)):
            fail("--%s %s: not an executable file" % (name, b))
        bins[name] = b
    if a.work:
        work = os.path.abspath(a.work)
        if os.path.exists(work) and os.listdir(work):
            fail("--work %s: exists and is not empty" % work)
        os.makedirs(work, exist_ok=True)
    else:
        work = tempfile.mkdtemp(prefix="phonemenet_behaviour_")
    log = os.path.join(work, "log.txt")
    spec = os.path.join(SOURCE, "experiments", "table2.yaml")
    env_threads = ["--threads", str(a.threads)]
    try:
        # Both experiments write below the same <WORK>/exp name inside their own folder, so the
        # normalised paths agree.
        for name in ("before", "after"):
            root = os.path.join(work, name)
            os.makedirs(root)
            run([bins[name]] + env_threads + ["experiment", "run", spec, "--scale", "tiny", "--seeds", "1",
                                              "--out", os.path.join(root, "exp")], log)
        # The checkpoint both evaluate: the PhonemeNet run the "before" binary trained.
        base = os.path.join(work, "before", "exp")
        configs = sorted(glob.glob(os.path.join(base, "**", "PhonemeNet", "**", "config.yaml"), recursive=True))
        if not configs:
            fail("%s: no PhonemeNet run with a config.yaml below it" % base)
        run_dir = os.path.dirname(configs[0])
        if os.path.basename(run_dir) == "phonemenet":
            run_dir = os.path.dirname(run_dir)
        for name in ("before", "after"):
            run([bins[name]] + env_threads + ["evaluate", "--config", configs[0], "--run", run_dir, "--diagnose",
                                              "--samples", "2", "--diversity-pairs", "1", "--out", os.path.join(work, name, "eval")], log)
        failures = []
        # Longest first: <work>/before and <work>/after, then the work folder itself.
        roots = [os.path.join(work, "before"), os.path.join(work, "after"), work]
        for rel in ("exp/results.json", "eval/results.json"):
            before, after = (load_json(os.path.join(work, n, rel), roots) for n in ("before", "after"))
            for key in a.new_key:
                if key in before:
                    failures.append("%s: --new-key %s is there before the change" % (rel, key))
                if key in after:
                    del after[key]
                elif rel == "exp/results.json":
                    failures.append("%s: --new-key %s is missing after the change" % (rel, key))
            compare(rel, before, after, failures)
        for rel in ("exp/table.csv", "eval/table.csv"):
            compare(rel, *(load_csv(os.path.join(work, n, rel), roots) for n in ("before", "after")), failures)
        if failures:
            for f in failures:
                print("check_behaviour: " + f, file=sys.stderr)
            fail("the two builds behave differently (work folder kept: %s)" % work)
        print("check_behaviour: identical (timing fields and the work folder's path aside)")
    except SystemExit:
        a.keep = True
        raise
    finally:
        if not a.keep:
            shutil.rmtree(work, ignore_errors=True)
        else:
            print("check_behaviour: work folder %s" % work, file=sys.stderr)


if __name__ == "__main__":
    main()
