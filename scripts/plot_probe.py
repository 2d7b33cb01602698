#!/usr/bin/python3
"""The phone probes of `phonemenet pretrain encoder` (probe.json) as one bar chart.

Usage: plot_probe.py PROBE.json --out FILE.png

For each probe (the phone itself, the previous phone, the next phone) the held-out accuracy of a
linear classifier on the pretrained encoder's frozen embeddings beside the same probe on the randomly
initialised encoder the pretraining started from; the dotted line is the majority class (chance).
"""
import argparse
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("probe")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    with open(a.probe) as f:
        probe = json.load(f)
    names = ["identity", "previous", "next"]
    labels = {"identity": "this phone", "previous": "previous phone", "next": "next phone"}
    for which in ("pretrained", "random"):
        for n in names:
            if n not in probe.get(which, {}):
                sys.exit(f"error: {a.probe}: no {which}.{n} probe")
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    w = 0.36
    for i, n in enumerate(names):
        p = probe["pretrained"][n]["accuracy"]
        r = probe["random"][n]["accuracy"]
        m = probe["pretrained"][n]["majority"]
        ax.bar(i - w / 2, p, w, color="#2a7ab9", label="pretrained (flite TTS)" if i == 0 else None)
        ax.bar(i + w / 2, r, w, color="#bbbbbb", label="random init" if i == 0 else None)
        ax.plot([i - w, i + w], [m, m], ":", color="black", label="majority class" if i == 0 else None)
        ax.text(i - w / 2, p + 0.01, f"{p:.3f}", ha="center", fontsize=8)
        ax.text(i + w / 2, r + 0.01, f"{r:.3f}", ha="center", fontsize=8)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels([labels[n] for n in names])
    ax.set_ylim(0, 1.22)
    ax.set_ylabel("held-out accuracy")
    rows = probe["pretrained"]["identity"]["test_rows"]
    ax.set_title(f"Linear probes on frozen phone embeddings ({rows} held-out phones)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", ncol=3, frameon=False)
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)


if __name__ == "__main__":
    main()
