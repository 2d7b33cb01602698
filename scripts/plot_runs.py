#!/usr/bin/python3
"""Loss curves of one or more training runs (metrics.jsonl) to one PNG.

Usage: plot_runs.py RUN_DIR... --out FILE.png

A RUN_DIR is a stage folder (holding metrics.jsonl) or a run directory holding vqvae/ and/or
phonemenet/ stage folders (each becomes its own curve). One panel per loss term; training curves
dashed, validation solid, one colour per run; a last panel shows the learning rate per step.
"""
import argparse
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SKIP = {"perplexity"}  # logged per batch; the epoch statistics carry the real value


def stage_dirs(path):
    if os.path.isfile(os.path.join(path, "metrics.jsonl")):
        return [path]
    found = [os.path.join(path, s) for s in ("vqvae", "phonemenet")
             if os.path.isfile(os.path.join(path, s, "metrics.jsonl"))]
    if not found:
        sys.exit(f"error: {path}: no metrics.jsonl (neither a stage folder nor a run directory)")
    return found


def read(path):
    steps, epochs = [], []
    with open(os.path.join(path, "metrics.jsonl")) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                j = json.loads(line)
            except json.JSONDecodeError:
                continue
            if j.get("kind") == "step":
                steps.append(j)
            elif j.get("kind") == "epoch":
                epochs.append(j)
    return steps, epochs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--format", default=None, help="image format (default: from --out's extension)")
    ap.add_argument("--name", default=None, help="what --out stands for in the JSON (the CLI writes a temporary file)")
    args = ap.parse_args()
    runs = []
    for r in args.runs:
        for d in stage_dirs(r):
            label = os.path.relpath(d)
            runs.append((label,) + read(d))
    terms = []
    for _, _, epochs in runs:
        for e in epochs:
            for part in ("train", "val"):
                for k in e.get(part, {}):
                    if k not in terms and k not in SKIP:
                        terms.append(k)
    stats = []
    for _, _, epochs in runs:
        for e in epochs:
            for k in e.get("stats", {}):
                if k in ("perplexity", "used_fraction") and k not in stats:
                    stats.append(k)
    panels = terms + stats + ["lr"]
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 3.4 * rows), squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    summary = []
    for i, name in enumerate(panels):
        ax = axes[i // cols][i % cols]
        for r, (label, steps, epochs) in enumerate(runs):
            c = colours[r % len(colours)]
            if name == "lr":
                ax.plot([s["step"] for s in steps], [s["lr"] for s in steps], color=c, label=label)
                ax.set_xlabel("step")
                continue
            if name in stats:
                pts = [(e["epoch"], e["stats"][name]) for e in epochs if name in e.get("stats", {})]
                if pts:
                    ax.plot(*zip(*pts), color=c, label=label)
                ax.set_xlabel("epoch")
                continue
            for part, style in (("train", "--"), ("val", "-")):
                pts = [(e["epoch"], e[part][name]) for e in epochs
                       if name in e.get(part, {}) and e[part][name] is not None]
                if pts:
                    ax.plot(*zip(*pts), style, color=c, label=f"{label} {part}")
                    if name == "loss":
                        summary.append(f"{label} {part}: {pts[0][1]:.5g} -> {pts[-1][1]:.5g}")
            ax.set_xlabel("epoch")
            if all(v > 0 for _, steps_, ep in runs for e in ep for p in ("train", "val")
                   for k, v in e.get(p, {}).items() if k == name and v is not None):
                ax.set_yscale("log")
        ax.set_title(name)
        ax.grid(alpha=0.3)
    for j in range(len(panels), rows * cols):
        axes[j // cols][j % cols].axis("off")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    fig.savefig(args.out, dpi=90, format=args.format)
    print(json.dumps({"png": args.name or args.out, "runs": [r[0] for r in runs], "panels": panels, "loss": summary}))


if __name__ == "__main__":
    main()
