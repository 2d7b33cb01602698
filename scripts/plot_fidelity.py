#!/usr/bin/env python3
"""Bars of MVE, LVE and bilabial closure for the rows of several `evaluate` folders side by side.

    scripts/plot_fidelity.py LABEL=EVAL_DIR... [--rows run,run/train_fed,run/vq_recon] --out FIG.png

Each EVAL_DIR is an `evaluate --out` folder (results.json); its run rows are named after the run
folder, so `--rows` uses `run` for the run's own row and `run/SUFFIX` for its diagnostic rows, plus
`phoneme_mean` (taken from the first folder). Values are in mm / mm² (the rig's unit times
results.json's mm_per_unit when the rig has units).
"""
import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from eval_rows import load_results, mm_per_unit, parse_spec, resolve_row  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("evals", nargs="+", help="LABEL=EVAL_DIR")
    ap.add_argument("--rows", default="run,run/train_fed,run/vq_recon")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bars = []  # (label, MVE, LVE, closure)
    for k, spec in enumerate(a.evals):
        label, d, _ = parse_spec(spec)
        r, path = load_results(d)
        mm = mm_per_unit(r)
        for row in a.rows.split(","):
            if row == "phoneme_mean" and k > 0:
                continue
            name = resolve_row(r, row, path, spec)
            e = r["methods"][name]
            vals = (e["MVE"] * mm, e["LVE"] * mm * mm, 100 * e["lipsync"]["closure_rate"])
            if not all(math.isfinite(v) for v in vals):
                sys.exit("error: %s: %s has a non-finite metric" % (path, name))
            bars.append(("%s %s" % (label, row.replace("run", "").lstrip("/") or "model") if row != "phoneme_mean"
                         else "phoneme_mean",) + vals)
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
    for ax, (title, col) in zip(axes, [("MVE (mm)", 1), ("LVE (mm²)", 2), ("bilabial closure (%)", 3)]):
        ys = [b[col] for b in bars]
        colors = ["#999999" if b[0] == "phoneme_mean" else "C%d" % (i % 10) for i, b in enumerate(bars)]
        ax.barh(range(len(bars)), ys, color=colors)
        ax.set_yticks(range(len(bars)))
        ax.set_yticklabels([b[0] for b in bars] if col == 1 else [], fontsize=7)
        ax.invert_yaxis()
        ax.set_title(title, fontsize=9)
        ax.tick_params(axis="x", labelsize=7)
        pm = [b[col] for b in bars if b[0] == "phoneme_mean"]
        if pm:
            ax.axvline(pm[0], color="#555555", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(a.out, dpi=80)
    print(json.dumps({"png": a.out, "bars": bars}))


if __name__ == "__main__":
    main()
