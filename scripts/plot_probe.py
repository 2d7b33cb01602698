#!/usr/bin/python3
"""The phone probes of `phonemenet pretrain encoder` / `pretrain probe` (probe.json) as bar charts.

Usage: plot_probe.py PROBE.json --out FILE.png

For each probe (the phone itself, the previous phone, the next phone) the held-out accuracy of a
linear classifier on the pretrained encoder's frozen embeddings beside the same probe on the randomly
initialised encoder the pretraining started from; the dotted line is the majority class (chance).
Right: R² of ridge regressions of each phone's mean log-mel and log duration from its embedding.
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
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.6, 3.6), gridspec_kw={"width_ratios": [3, 2]})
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
    ax.set_title(f"Linear classifiers ({rows} held-out phones)", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", ncol=3, frameon=False)
    regs = [k for k in ("mel", "duration") if k in probe["pretrained"] and k in probe["random"]]
    for i, n in enumerate(regs):
        p = probe["pretrained"][n]["r2"]
        r = probe["random"][n]["r2"]
        bx.bar(i - w / 2, p, w, color="#2a7ab9")
        bx.bar(i + w / 2, r, w, color="#bbbbbb")
        bx.text(i - w / 2, max(p, 0) + 0.01, f"{p:.3f}", ha="center", fontsize=8)
        bx.text(i + w / 2, max(r, 0) + 0.01, f"{r:.3f}", ha="center", fontsize=8)
    bx.set_xticks(range(len(regs)))
    bx.set_xticklabels({"mel": "phone's mean log-mel", "duration": "phone's log duration"}[n] for n in regs)
    bx.set_ylim(min(0, *(probe[w_][n]["r2"] for w_ in ("pretrained", "random") for n in regs)) - 0.02, 1.1)
    bx.axhline(0, color="black", linewidth=0.6)
    bx.set_ylabel("held-out R²")
    bx.set_title("Ridge regressions from the embedding", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)


if __name__ == "__main__":
    main()
