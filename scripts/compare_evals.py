#!/usr/bin/env python3
"""Rows of several `evaluate` folders on one table, and paired differences against a reference row.

    scripts/compare_evals.py LABEL=EVAL_DIR[:ROW]... [--reference LABEL] [--resamples 2000] [--seed 0]

Each EVAL_DIR is an `evaluate --out` folder (results.json). ROW names a row of it (default: the
folder's one trained run, the row that is neither zero, phoneme_mean nor a diagnostic RUN/SUFFIX);
`phoneme_mean`, `RUN/train_fed` etc. are rows too, and `:run/train_fed` means that suffix of the
folder's run. Printed per row: MVE (mm), LVE (mm²), bilabial closure (%), code accuracy. Against the
reference (default: the first), for MVE and LVE, the paired difference (row − reference) over the
utterances both scored, with a frame-weighted bootstrap 95 % interval (utterances resampled with
replacement, each utterance's metric weighted by its frames, as evaluate pools frames), and for
closure the paired difference in closed spans. Every utterance must be in both rows, with finite
values: anything else is an error, never a number.
"""
import argparse
import json
import math
import os
import random
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_rows import fail, load_results, mm_per_unit, parse_spec, resolve_row  # noqa: E402


def load(spec):
    label, eval_dir, row = parse_spec(spec)
    r, path = load_results(eval_dir)
    row = resolve_row(r, row, path, spec)
    tau = (r.get("lipsync") or {}).get("tau")
    return label, row, r["methods"][row], mm_per_unit(r), path, tau


def per_utt(m, key, scale, path, row):
    out = {}
    for utt, v in m["per_sequence"].items():
        x = v.get(key)
        if x is None or not math.isfinite(x) or not math.isfinite(v.get("frames", float("nan"))):
            fail("%s: row %s, utterance %s: %s is %r" % (path, row, utt, key, x))
        out[utt] = (x * scale, v["frames"])
    return out


def closed_spans(m, tau):
    out = {}
    for utt, v in m["per_sequence"].items():
        gaps = (v.get("lipsync") or {}).get("min_gap") or []
        out[utt] = sum(1 for g in gaps if g <= tau)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rows", nargs="+", help="LABEL=EVAL_DIR[:ROW]")
    ap.add_argument("--reference", help="label of the reference row (default: the first)")
    ap.add_argument("--resamples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rows = [load(s) for s in a.rows]
    ref_label = a.reference or rows[0][0]
    refs = [r for r in rows if r[0] == ref_label]
    if not refs:
        fail("--reference %s is not one of the labels" % ref_label)
    ref = refs[0]
    print("| row | MVE (mm) | LVE (mm²) | closure (%%) | code acc | ΔMVE vs %s [95 %%] | ΔLVE [95 %%] | Δclosed spans |"
          % ref_label)
    print("|---|---:|---:|---:|---:|---|---|---:|")
    rng = random.Random(a.seed)
    ref_mve = per_utt(ref[2], "MVE", ref[3], ref[4], ref[1])
    ref_lve = per_utt(ref[2], "LVE", ref[3] ** 2, ref[4], ref[1])
    utts = sorted(ref_mve)
    draws = [[rng.randrange(len(utts)) for _ in utts] for _ in range(a.resamples)]
    tau = ref[5]
    ref_closed = closed_spans(ref[2], tau) if tau is not None else None
    for label, row, m, mm, path, _ in rows:
        s = mm  # the rig unit -> mm (results.json is in the rig unit)
        mve, lve = per_utt(m, "MVE", s, path, row), per_utt(m, "LVE", s * s, path, row)
        if sorted(mve) != utts:
            fail("%s: row %s scored other utterances than the reference %s" % (path, row, ref[4]))
        lip = m.get("lipsync") or {}
        acc = (m.get("diagnostics") or {}).get("code_accuracy")
        cells = ["%.3f" % (m["MVE"] * s), "%.2f" % (m["LVE"] * s * s),
                 "%.1f" % (100 * lip["closure_rate"]) if "closure_rate" in lip else "",
                 "%.3f" % acc if isinstance(acc, (int, float)) else ""]
        if label == ref_label:
            print("| %s | %s | — | — | — |" % (label, " | ".join(cells)))
            continue
        diffs = []
        for mine, theirs in ((mve, ref_mve), (lve, ref_lve)):
            d = [(mine[u][0] - theirs[u][0], mine[u][1]) for u in utts]
            def mean(idx):
                w = sum(d[i][1] for i in idx)
                return sum(d[i][0] * d[i][1] for i in idx) / w
            point = mean(range(len(utts)))
            boot = sorted(mean(ix) for ix in draws)
            lo, hi = boot[int(0.025 * len(boot))], boot[min(len(boot) - 1, int(0.975 * len(boot)))]
            diffs.append("%+.3f [%+.3f, %+.3f]" % (point, lo, hi))
        closed = ""
        if ref_closed is not None:
            mine = closed_spans(m, tau)
            closed = "%+d" % sum(mine.get(u, 0) - ref_closed[u] for u in utts)
        print("| %s | %s | %s | %s |" % (label, " | ".join(cells), " | ".join(diffs), closed))


if __name__ == "__main__":
    main()
