#!/usr/bin/env python3
"""The learning curve of experiments/learning_curve.yaml: LVE and MVE against training sentences.

    scripts/plot_learning_curve.py results/learning/n40 results/learning/n160 ... --out FIG.png [--table]

Each folder is an `experiment run` output (results.json) of one scale of the spec; its training-set
size is read from its corpus marker (corpus.json: sentences and held_out). Rows drawn: PhonemeNet,
PhonemeNet/vq_recon (the VQ bound), no_vq_prior and phoneme_mean, at the mean over seeds with the
seeds' standard deviation as error bars. --table also prints a Markdown table. A folder without a
row or a metric, or with a non-finite value, is an error, never a gap in the figure.
"""
import argparse
import json
import math
import os
import sys

ROWS = ["PhonemeNet", "PhonemeNet/vq_recon", "no_vq_prior", "phoneme_mean"]


def fail(msg):
    sys.exit("error: " + msg)


def read(folder):
    try:
        with open(os.path.join(folder, "results.json")) as f:
            res = json.load(f)
        with open(os.path.join(folder, "corpus.json")) as f:
            corpus = json.load(f)
    except (OSError, ValueError) as e:
        fail("%s: %s" % (folder, e))
    sentences = corpus["sentences"]
    held = round(sentences * corpus["held_out"])
    train = sentences - held
    mm = (res.get("units") or {}).get("mm_per_unit") or 1.0
    values = {}
    for row in ROWS:
        m = res["methods"].get(row)
        if m is None:
            fail("%s: no row %s" % (folder, row))
        for metric, scale in (("MVE", mm), ("LVE", mm * mm)):
            v = m["metrics"].get(metric) or {}
            mean, std = v.get("mean"), v.get("std") or 0.0
            if not isinstance(mean, (int, float)) or not math.isfinite(mean) or not math.isfinite(std):
                fail("%s: %s %s is %r" % (folder, row, metric, mean))
            values[(row, metric)] = (mean * scale, std * scale)
    return train, values


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--table", action="store_true")
    a = ap.parse_args()
    points = sorted(read(f) for f in a.folders)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), dpi=100)
    xs = [p[0] for p in points]
    for ax, metric, unit in ((axes[0], "LVE", "mm²"), (axes[1], "MVE", "mm")):
        for row, style in zip(ROWS, ("o-", "s--", "^-", "k:")):
            ys = [p[1][(row, metric)][0] for p in points]
            es = [p[1][(row, metric)][1] for p in points]
            ax.errorbar(xs, ys, yerr=es, fmt=style, capsize=3, label=row.replace("PhonemeNet/vq_recon", "VQ bound"))
        ax.set_xscale("log")
        ax.set_xticks(xs)
        ax.set_xticklabels([str(x) for x in xs])
        ax.set_xlabel("training sentences (x 4 subjects)")
        ax.set_ylabel("%s (%s)" % (metric, unit))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from safe_output import write_output  # noqa: E402  the house rules for outputs
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    write_output(a.out, buf.getvalue())
    if a.table:
        print("| training sentences | " + " | ".join("%s LVE (mm²)" % r for r in ROWS) + " |")
        print("|---:|" + "---:|" * len(ROWS))
        for train, v in points:
            print("| %d | " % train + " | ".join("%.2f ± %.2f" % v[(r, "LVE")] for r in ROWS) + " |")


if __name__ == "__main__":
    main()
