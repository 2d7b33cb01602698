#!/usr/bin/env python3
"""The inner-lip opening of one utterance for rows of several `evaluate` folders, on one plot.

    scripts/plot_lip_opening.py LABEL=EVAL_DIR[:ROW]... --sequence S01/sent_0004 [--sequence ...] \\
        [--gt-from 0] --out FIG.png

Each EVAL_DIR is an `evaluate --out` folder; its plots.json holds the opening curves of the
utterances evaluate plotted (`--plot-sequences`). ROW is resolved as scripts/eval_rows.py says (default:
the folder's trained run). GT, the P/B/M spans and the closure threshold τ come from the folder
--gt-from names (by position) and must agree with every other folder's GT. Curves in mm.
"""
import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_rows import fail, load_results, mm_per_unit, parse_spec, resolve_row  # noqa: E402


def load_plots(eval_dir):
    path = os.path.join(eval_dir, "plots.json")
    try:
        with open(path) as f:
            p = json.load(f)
    except (OSError, ValueError) as e:
        fail("%s: %s" % (path, e))
    return {s["id"]: s for s in p.get("sequences", [])}, p, path


def finite(curve, what):
    if not curve or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in curve):
        fail("%s: missing or non-finite values" % what)
    return curve


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rows", nargs="+", help="LABEL=EVAL_DIR[:ROW]")
    ap.add_argument("--sequence", action="append", required=True, help="utterance id (repeatable)")
    ap.add_argument("--gt-from", type=int, default=0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    if not 0 <= a.gt_from < len(a.rows):
        fail("--gt-from %d: there are %d rows" % (a.gt_from, len(a.rows)))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []  # (label, row, sequences by id, mm per unit, path)
    for spec in a.rows:
        label, d, row = parse_spec(spec)
        r, path = load_results(d)
        row = resolve_row(r, row, path, spec)
        seqs, plots, ppath = load_plots(d)
        rows.append((label, row, seqs, mm_per_unit(r), ppath, plots))
    gt_label, _, gt_seqs, gt_mm, gt_path, gt_plots = rows[a.gt_from]
    tau = gt_plots.get("tau")
    fps = gt_plots.get("fps")
    if not (isinstance(tau, (int, float)) and math.isfinite(tau) and isinstance(fps, (int, float)) and fps > 0):
        fail("%s: no finite tau / fps" % gt_path)
    fig, axes = plt.subplots(len(a.sequence), 1, figsize=(8, 2.3 * len(a.sequence)), squeeze=False)
    for ax, sid in zip(axes[:, 0], a.sequence):
        if sid not in gt_seqs:
            fail("%s: no sequence %s (plotted: %s)" % (gt_path, sid, ", ".join(gt_seqs)))
        s = gt_seqs[sid]
        gt = finite(s["lip_opening"].get("GT"), "%s: %s GT" % (gt_path, sid))
        t = [i / fps for i in range(len(gt))]
        for b in s.get("bilabials", []):
            ax.axvspan(b[0] / fps, b[1] / fps, color="#f4cccc", lw=0)
            ax.text(b[0] / fps, max(gt) * gt_mm, b[2], fontsize=7, color="#aa0000")
        ax.plot(t, [v * gt_mm for v in gt], color="black", lw=2, label="GT")
        for k, (label, row, seqs, mm, ppath, _) in enumerate(rows):
            if sid not in seqs:
                fail("%s: no sequence %s" % (ppath, sid))
            other_gt = finite(seqs[sid]["lip_opening"].get("GT"), "%s: %s GT" % (ppath, sid))
            if len(other_gt) != len(gt) or any(abs(x * mm - y * gt_mm) > 1e-6 for x, y in zip(other_gt, gt)):
                fail("%s: the GT of %s differs from %s's: not the same test data" % (ppath, sid, gt_path))
            curve = finite(seqs[sid]["lip_opening"].get(row), "%s: %s row %s" % (ppath, sid, row))
            ax.plot(t, [v * mm for v in curve], lw=1.2, color="#999999" if row == "phoneme_mean" else "C%d" % k,
                    label=label)
        ax.axhline(tau * gt_mm, color="#555555", lw=0.8, ls="--", label="closure threshold τ")
        ax.set_title("%s: %s" % (sid, s.get("text", "")), fontsize=8)
        ax.set_ylabel("inner-lip gap (mm)", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("time (s)", fontsize=7)
    axes[0, 0].legend(fontsize=6, ncol=3, loc="upper right")
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)
    print(json.dumps({"png": a.out, "rows": [r[0] for r in rows], "sequences": a.sequence}))


if __name__ == "__main__":
    main()
