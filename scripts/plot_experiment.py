# Bar charts of an experiment table (written by `phonemenet experiment run`, which embeds this file):
# one panel per metric, a bar per method at its mean over seeds, error bars = the standard deviation
# over seeds, black ticks = the 95 % bootstrap interval over test utterances, a star over methods whose
# paired comparison with the reference is significant.
#   /usr/bin/python3 plot_experiment.py OUT/results.json OUT/figures
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

results = json.load(open(sys.argv[1]))
out = sys.argv[2]
# The metrics, their titles, units and which way is better: the experiment's metric table.
described = results.get("metrics") or []
if not described:
    sys.exit("plot_experiment.py: %s has no 'metrics' list (written by an older phonemenet?)" % sys.argv[1])
labels = {m["key"]: m["title"] + (" (%s)" % m["unit"] if m.get("unit") else "") for m in described}
better = {m["key"]: m.get("better") for m in described}
methods = results.get("method_order") or list(results["methods"].keys())
reference = results.get("reference")
metrics = [m for m in labels if any(m in results["methods"][n]["metrics"] for n in methods)]
cols = 4
rows = math.ceil(len(metrics) / cols)
fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
for ax, metric in zip(axes.flat, metrics):
    xs, means, stds, los, his, names, stars = [], [], [], [], [], [], []
    for i, n in enumerate(methods):
        m = results["methods"][n]["metrics"].get(metric)
        if m is None or m.get("mean") is None:
            continue
        xs.append(len(xs))
        means.append(m["mean"])
        stds.append(m["std"] if m.get("std") is not None else 0.0)
        lo, hi = m["interval_95"]
        los.append(m["mean"] - lo if lo is not None else 0.0)
        his.append(hi - m["mean"] if hi is not None else 0.0)
        names.append(n)
        stars.append(bool(m.get("vs_reference", {}).get("significant")))
    bar_colors = [colors[methods.index(n) % len(colors)] for n in names]
    ax.bar(xs, means, color=bar_colors, yerr=stds, capsize=4, alpha=0.85, label="mean ± std over seeds")
    ax.errorbar([x + 0.22 for x in xs], means, yerr=[los, his], fmt="none", ecolor="black", elinewidth=1,
                capsize=2, label="95 % bootstrap (utterances)")
    for x, mu, s, star in zip(xs, means, his, stars):
        if star:
            ax.annotate("*", (x, mu + s), ha="center", va="bottom", fontsize=12)
    ax.set_xticks(xs)
    ax.set_xticklabels(names, rotation=60, ha="right", fontsize=7)
    ax.set_title(labels[metric], fontsize=10)
    if better.get(metric) == "closest_to_zero":
        ax.axhline(0, color="gray", linewidth=0.8)
    ax.grid(axis="y", alpha=0.3)
for ax in list(axes.flat)[len(metrics):]:
    ax.axis("off")
handles, leg = axes.flat[0].get_legend_handles_labels()
fig.legend(handles, leg, loc="upper right", fontsize=8)
fig.suptitle(f"{len(results.get('seeds', []))} seeds, {results.get('utterances')} test utterances; "
             f"* = differs from {reference} (paired bootstrap)", fontsize=10)
fig.tight_layout(rect=(0, 0, 1, 0.95))
fig.savefig(os.path.join(out, "bars.png"), dpi=110)
