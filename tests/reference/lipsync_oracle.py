#!/usr/bin/python3
"""NumPy oracle of the lip-sync metrics (evaluation/lipsync.h), written from their definitions in
evaluation/README.md and computed only from the files `phonemenet evaluate` exports.

    lipsync_oracle.py GT_DIR PRED_DIR OUT.json [--pad 1] [--max-lag 10] [--fraction 0.25]
        GT_DIR    written by `evaluate --export-gt`: <file>.npy [T, V*3] deltas, templates/<subject>.npy,
                  regions.json (lip_inner_upper/lower, mouth_corner_left/right, vertical_axis,
                  vertical_up, fps), alignments/<file>.json (subject, phones, durations)
        PRED_DIR  an external method folder (method.yaml kind: deltas, one sample, the exported
                  vertices) with the same files. Scope: corpora without masked (unmeasured) frames;
                  the C++ leaves those out, and --export-gt does not export the mask.
        OUT.json  {"tau", "GT": {...}, "method": {...}}, each with closure_rate, gap_mae, correlation,
                  lag_median_ms, lag_p25_ms, lag_p75_ms, width_ratio, narrowing, pass_through, bilabials
Exit code 77 when numpy cannot be imported.
"""
import glob
import json
import os
import sys

try:
    import numpy as np
except ImportError as e:  # the C++ test skips on exit code 77
    print("lipsync_oracle: %s" % e)
    sys.exit(77)

BILABIAL = {"P", "B", "M"}
ROUNDED = {"UW", "OW", "W"}
OPEN = {"AA", "AE", "AH", "AO", "AW", "AY"}


def base(phone):
    if len(phone) >= 2 and phone[-1] in "012" and phone[-2].isalpha():
        return phone[:-1]
    return phone


def spans(phones, durations, cls):
    out, t = [], 0
    for p, d in zip(phones, durations):
        if d > 0 and base(p) in cls:
            out.append((t, t + d))
        t += d
    return out


def curves(deltas, tpl, reg):
    pos = deltas.astype(np.float64).reshape(deltas.shape[0], -1, 3) + tpl.astype(np.float64)[None]
    ax, up = reg["vertical_axis"], reg["vertical_up"]
    gap = up * (pos[:, reg["lip_inner_upper"], ax].mean(1) - pos[:, reg["lip_inner_lower"], ax].mean(1))
    left = pos[:, reg["mouth_corner_left"], :].mean(1)
    right = pos[:, reg["mouth_corner_right"], :].mean(1)
    return gap, np.linalg.norm(left - right, axis=1)


def pearson(a, b):
    n = min(len(a), len(b))
    a, b = np.asarray(a[:n]), np.asarray(b[:n])
    if n < 3:
        return None
    ma, mb = a.mean(), b.mean()
    a, b = a - ma, b - mb
    saa, sbb = (a * a).sum(), (b * b).sum()
    tiny = 1e-24 * n * (1 + ma * ma + mb * mb)  # lipsync.cpp's test for a constant curve
    if saa <= tiny or sbb <= tiny:
        return None
    return float((a * b).sum() / np.sqrt(saa * sbb))


def lag(a, b, max_lag):
    T = min(len(a), len(b))
    L = max(0, min(max_lag, T // 3))
    best, best_l = -2.0, None
    for k in range(0, 2 * L + 1):
        l = (k + 1) // 2 if k % 2 == 1 else -(k // 2)
        t0, t1 = max(0, -l), min(T, T - l)
        if t1 - t0 < 3:
            continue
        r = pearson(a[t0:t1], b[t0 + l:t1 + l])
        if r is not None and r > best + 1e-12:
            best, best_l = r, l
    return best_l


def score(seqs, pred_of, tau, floor):
    n_bil = closed = 0
    err = 0.0
    rs, lags = [], []
    w = wg = nn = ng = 0.0
    frames = 0
    all_frames = below = 0
    for s in seqs:
        gap, width = pred_of(s)
        T = min(len(s["gap"]), len(gap))
        all_frames += T
        below += int((gap[:T] < floor).sum())
        for b, e in s["bil"]:
            t0, t1 = max(0, b - PAD), min(T, e + PAD)
            if t1 <= t0:
                continue
            mg, mp = s["gap"][t0:t1].min(), gap[t0:t1].min()
            n_bil += 1
            closed += mp <= tau
            err += abs(mp - mg)
        r = pearson(s["gap"][:T], gap[:T])
        if r is not None:
            rs.append(r)
        l = lag(s["gap"][:T], gap[:T], MAX_LAG)
        if l is not None:
            lags.append(l * 1000.0 / s["fps"])
        for b, e in s["round"]:
            for t in range(b, min(T, e)):
                frames += 1
                w += width[t]
                wg += s["width"][t]
                nn += s["w0"] - width[t]
                ng += s["w0"] - s["width"][t]
    out = {"bilabials": n_bil,
           "closure_rate": closed / n_bil if n_bil else None,
           "gap_mae": err / n_bil if n_bil else None,
           "correlation": float(np.mean(rs)) if rs else None,
           "lag_median_ms": float(np.percentile(lags, 50)) if lags else None,
           "lag_p25_ms": float(np.percentile(lags, 25)) if lags else None,
           "lag_p75_ms": float(np.percentile(lags, 75)) if lags else None,
           "width_ratio": w / wg if frames and wg > 0 else None,
           "narrowing": nn / ng if frames and ng > 0 else None,
           "pass_through": below / all_frames if all_frames else None}
    return out


def main():
    global PAD, MAX_LAG
    args = sys.argv[1:]
    opts = {"--pad": 1, "--max-lag": 10, "--fraction": 0.25}
    pos = []
    i = 0
    while i < len(args):
        if args[i] in opts:
            opts[args[i]] = float(args[i + 1])
            i += 2
        else:
            pos.append(args[i])
            i += 1
    gt_dir, pred_dir, out = pos
    PAD, MAX_LAG = int(opts["--pad"]), int(opts["--max-lag"])
    reg = json.load(open(os.path.join(gt_dir, "regions.json")))
    fps = reg["fps"]
    seqs = []
    for apath in sorted(glob.glob(os.path.join(gt_dir, "alignments", "*.json"))):
        a = json.load(open(apath))
        stem = os.path.splitext(os.path.basename(apath))[0]
        tpl = np.load(os.path.join(gt_dir, "templates", a["subject"] + ".npy"))
        gap, width = curves(np.load(os.path.join(gt_dir, stem + ".npy")), tpl, reg)
        g0, w0 = curves(np.zeros((1, tpl.size), np.float32), tpl, reg)
        seqs.append({"stem": stem, "tpl": tpl, "gap": gap, "width": width, "g0": g0[0], "w0": w0[0], "fps": fps,
                     "bil": spans(a["phones"], a["durations"], BILABIAL),
                     "round": spans(a["phones"], a["durations"], ROUNDED),
                     "open": spans(a["phones"], a["durations"], OPEN)})
    pieces = [s["gap"][b:min(e, len(s["gap"]))] for s in seqs for b, e in s["open"]]
    opened = np.concatenate(pieces) if pieces else np.zeros(0)
    closed = [s["gap"][max(0, b - PAD):min(len(s["gap"]), e + PAD)].min() for s in seqs for b, e in s["bil"]
              if min(len(s["gap"]), e + PAD) > max(0, b - PAD)]
    if len(closed) == 0 or len(opened) == 0:  # the C++ gives NaN: nothing to compare
        json.dump({"tau": None, "pass_floor": None}, open(out, "w"))
        return
    c = np.percentile(closed, 50)
    tau = float(c + opts["--fraction"] * (np.percentile(opened, 50) - c))

    def predicted(s):
        p = np.load(os.path.join(pred_dir, s["stem"] + ".npy"))
        if p.ndim == 3 and p.shape[-1] == 3:
            p = p.reshape(p.shape[0], -1)
        return curves(p, s["tpl"], reg)

    floor = float(min(s["gap"].min() for s in seqs) - (tau - c))
    result = {"tau": tau, "pass_floor": floor, "GT": score(seqs, lambda s: (s["gap"], s["width"]), tau, floor),
              "method": score(seqs, predicted, tau, floor)}
    json.dump(result, open(out, "w"), indent=1)


if __name__ == "__main__":
    main()
