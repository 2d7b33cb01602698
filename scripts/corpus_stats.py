#!/usr/bin/python3
"""Motion statistics of a folder of Live Link Face (LLF) CSV takes, against real-capture targets.

Usage:
  /usr/bin/python3 scripts/corpus_stats.py DIR [--rig ICT_DIR] [--rate 30] [--json OUT.json]

DIR is searched recursively for *.csv (a synth corpus, or a folder of real LLF exports). Every take
is first viewed at --rate Hz (default 30: rows nearest to a 1/rate grid of the take's timecodes),
so 60 Hz synthetic takes and 30 Hz captures compare frame for frame. Rows whose 52 shape values are
all zero (tracking loss) are dropped before any statistic.

Statistics (the table of issue 18; "targets" are the acceptance bounds of that issue):
  close_gt_jaw        % of frames with mouthClose > jawOpen + 0.05
  corr_jaw_close      Pearson correlation of jawOpen and mouthClose over all frames
  lip_gap_p1          1st percentile of the ICT-FaceKit inner-lip gap (cm): y(landmark 62) - y(landmark 66)
                      of vertex_indices.json's 68 landmarks, the rig applied linearly to the weights
                      (browInnerUp / cheekPuff drive both halves; needs --rig, default ../shared/ict-facekit)
  blinks_per_min      eyeBlinkLeft rises above 0.5 (re-armed below 0.3), per minute of take; also the
                      per-subject rates, the share of inter-blink intervals of the same frame count as
                      the shortest one, and (for information) the intervals' coefficient of variation and
                      skewness; inside short takes long intervals are censored, so the skewness of
                      a long take is the telling one (tests/unit/datasets/test_synthetic_lips.cpp)
  jaw_speed_median    median |jawOpen[t] - jawOpen[t-1]| over speech frames
  jaw_speed_p99       99th percentile of the same
                      speech frames: with a TextGrid next to the CSV, frames between the first and
                      last non-empty interval of its `words` (else `phones`) tier; without one, all
  const_channels      % of present shape channels with std < 0.01, mean over takes
  pucker_std, funnel_std   standard deviation of mouthPucker / mouthFunnel over all frames
  press_left_mean     mean of mouthPressLeft
  brow_raises_per_min rises of max(browInnerUp, mean browOuterUp) above its take median + 0.1
                      (re-armed below median + 0.05), per minute; also the per-take range
  eye_yaw_std         std of LeftEyeYaw (rotation column), mean over takes (0 when absent)
  closed_vowels_pbm   % of vowels next to a P/B/M whose centre frame has a closed mouth
                      (ICT gap <= 0.2 cm; without the rig: mouthClose >= jawOpen - 0.03); needs TextGrids
Exit status 0; the table goes to stdout (markdown), --json writes the numbers.
"""
import argparse
import glob
import json
import math
import os
import re
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from arkit_names import ARKIT  # noqa: E402

IDX = {n.lower(): i for i, n in enumerate(ARKIT)}
ROT = ["headyaw", "headpitch", "headroll", "lefteyeyaw", "lefteyepitch", "lefteyeroll", "righteyeyaw",
       "righteyepitch", "righteyeroll"]
VOWELS = {"AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "IH", "IY", "OW", "OY", "UH", "UW"}

# (statistic, label, real captures, synthetic before issue 18, target, check)
TARGETS = [
    ("close_gt_jaw", "frames with mouthClose > jawOpen + 0.05 (%)", "0.0", "12", "<= 1", lambda v: v <= 1),
    ("corr_jaw_close", "corr(jawOpen, mouthClose)", "+0.75", "-0.22", ">= +0.3", lambda v: v >= 0.3),
    ("lip_gap_p1", "ICT inner-lip gap, 1st percentile (cm)", "+0.16", "-2.18", ">= -0.15",
     lambda v: v >= -0.15),
    ("blinks_per_min", "blinks per minute", "7-17", "22.5", "6-20", lambda v: 6 <= v <= 20),
    ("blink_min_interval_share", "  share of blink intervals at the minimum (%)", "-", "47", "small (< 15)",
     lambda v: v < 15),
    ("blink_interval_cv", "  blink intervals: coefficient of variation (info)", "-", "-", "-", None),
    ("blink_interval_skew", "  blink intervals: skewness (info; censored by take length)", "-", "-", "-", None),
    ("jaw_speed_median", "jawOpen |d| per frame, median (speech)", "0.008", "0.024", "<= 0.012",
     lambda v: v <= 0.012),
    ("jaw_speed_p99", "jawOpen |d| per frame, 99th percentile", "0.12-0.19", "0.17", "0.09-0.25",
     lambda v: 0.09 <= v <= 0.25),
    ("const_channels", "near-constant channels per take (%)", "10", "40", "<= 25", lambda v: v <= 25),
    ("pucker_std", "mouthPucker std", "0.086", "0.18", "<= 0.12", lambda v: v <= 0.12),
    ("funnel_std", "mouthFunnel std", "0.061", "0.13", "<= 0.10", lambda v: v <= 0.10),
    ("press_left_mean", "mouthPressLeft mean", "0.022", "0.077", "<= 0.05", lambda v: v <= 0.05),
    ("brow_raises_per_min", "brow raises per minute", "2-11", "0 / ~100", "a few (1-15)",
     lambda v: 1 <= v <= 15),
    ("brow_raises_take_max", "  brow raises per minute, busiest subject", "-", "~100", "<= 20",
     lambda v: v <= 20),
    ("eye_yaw_std", "eye rotation (LeftEyeYaw) std", "0.09-0.21", "0", "> 0.03", lambda v: v > 0.03),
    ("closed_vowels_pbm", "vowels next to P/B/M shut at their centre (%)", "-", "53", "<= 10",
     lambda v: v <= 10),
]


def parse_timecode(tc, tc_fps):
    h, m, s, f = tc.split(":")
    return int(h) * 3600 + int(m) * 60 + int(s) + float(f) / tc_fps


def read_llf(path, tc_fps=60.0):
    """-> (weights [T, 52] with NaN columns for absent shapes, present [52], rotations [T, 9] or None, times)."""
    with open(path) as f:
        header = f.readline().strip().split(",")
        rows = [line.strip().split(",") for line in f if line.strip()]
    cols = [h.strip().lower() for h in header]
    times = np.array([parse_timecode(r[0], tc_fps) for r in rows])
    w = np.zeros((len(rows), 52))
    present = np.zeros(52, bool)
    rot = np.zeros((len(rows), 9))
    has_rot = False
    data = np.array([[float(x) for x in r[1:]] for r in rows]) if rows else np.zeros((0, len(cols) - 1))
    for j, c in enumerate(cols[1:]):
        if c in IDX:
            w[:, IDX[c]] = data[:, j]
            present[IDX[c]] = True
        elif c in ROT:
            rot[:, ROT.index(c)] = data[:, j]
            has_rot = True
    return w, present, (rot if has_rot else None), times


def resample(times, rate):
    """Row indices nearest to a 1/rate grid over the take."""
    if len(times) < 2:
        return np.arange(len(times))
    grid = np.arange(times[0], times[-1] + 0.5 / rate, 1.0 / rate)
    j = np.clip(np.searchsorted(times, grid), 1, len(times) - 1)
    left = times[j - 1]
    pick = np.where(np.abs(grid - left) <= np.abs(times[j] - grid), j - 1, j)
    return np.unique(pick)


def read_textgrid(path):
    """-> {tier name: [(xmin, xmax, text)]} for the long TextGrid format."""
    tiers = {}
    cur = None
    xmin = xmax = None
    for line in open(path, encoding="utf-8"):
        t = line.strip()
        m = re.match(r'name = "(.*)"', t)
        if m:
            cur = tiers.setdefault(m.group(1), [])
            continue
        m = re.match(r"xmin = ([-0-9.eE+]+)", t)
        if m:
            xmin = float(m.group(1))
            continue
        m = re.match(r"xmax = ([-0-9.eE+]+)", t)
        if m:
            xmax = float(m.group(1))
            continue
        m = re.match(r'text = "(.*)"', t)
        if m and cur is not None:
            cur.append((xmin, xmax, m.group(1)))
    return tiers


def ict_lip_model(rig_dir):
    """-> (gap at rest, [52] gap change per unit weight) from the ICT-FaceKit OBJs, or None."""
    vi = os.path.join(rig_dir, "vertex_indices.json")
    if not os.path.isfile(vi):
        return None
    lm = json.load(open(vi))["idx_to_landmark_verts"]
    ids = [lm[62], lm[66]]

    def ys(path):
        out = {}
        i = 0
        want = set(ids)
        with open(path) as f:
            for line in f:
                if line.startswith("v "):
                    if i in want:
                        out[i] = float(line.split()[2])
                    i += 1
                    if i > max(ids):
                        break
        return out[ids[0]] - out[ids[1]]

    g0 = ys(os.path.join(rig_dir, "generic_neutral_mesh.obj"))
    coef = np.zeros(52)
    for k, name in enumerate(ARKIT):
        base = name[:-4] if name.endswith("Left") else name[:-5] if name.endswith("Right") else name
        suffix = "_L" if name.endswith("Left") else "_R" if name.endswith("Right") else ""
        files = [os.path.join(rig_dir, base + suffix + ".obj")]
        if not os.path.isfile(files[0]):
            files = [os.path.join(rig_dir, name + s + ".obj") for s in ("_L", "_R")]
        for p in files:
            if os.path.isfile(p):
                coef[k] += ys(p) - g0
    return g0, coef


def events(x, up, down):
    """Indices where x rises above `up` (re-armed when it falls below `down`)."""
    out, armed = [], True
    for i, v in enumerate(x):
        if armed and v > up:
            out.append(i)
            armed = False
        elif not armed and v < down:
            armed = True
    return out


def skew(x):
    x = np.asarray(x, float)
    if len(x) < 3 or x.std() == 0:
        return float("nan")
    return float(((x - x.mean()) ** 3).mean() / x.std() ** 3)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir")
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--rig", default=os.path.join(here, "..", "..", "shared", "ict-facekit"))
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--timecode-fps", type=float, default=60.0)
    ap.add_argument("--json")
    a = ap.parse_args()
    paths = sorted(glob.glob(os.path.join(a.dir, "**", "*.csv"), recursive=True))
    if not paths:
        sys.exit(f"corpus_stats: no .csv under {a.dir}")
    lip = ict_lip_model(a.rig) if a.rig else None

    all_w, speech_d, const_frac, yaw_std = [], [], [], []
    blink_n, minutes, intervals, take_blink_rates, brow_rates = 0, 0.0, [], [], []
    brow_n = 0
    vowels_pbm, vowels_closed = 0, 0
    by_subject = {}
    for p in paths:
        w, present, rot, times = read_llf(p, a.timecode_fps)
        keep = w.sum(1) > 0
        w, times = w[keep], times[keep]
        rot = rot[keep] if rot is not None else None
        if len(w) < 2:
            continue
        pick = resample(times, a.rate)
        w, times = w[pick], times[pick]
        rot = rot[pick] if rot is not None else None
        all_w.append(w)
        mins = (times[-1] - times[0] + 1.0 / a.rate) / 60.0
        minutes += mins
        subj = os.path.basename(os.path.dirname(p))
        s = by_subject.setdefault(subj, {"minutes": 0.0, "blinks": 0, "brows": 0})
        s["minutes"] += mins
        # Speech span and bilabial neighbours from the TextGrid.
        tg_path = os.path.splitext(p)[0] + ".TextGrid"
        speech = np.ones(len(w), bool)
        tg = read_textgrid(tg_path) if os.path.isfile(tg_path) else None
        if tg:
            tier = tg.get("words") or tg.get("phones") or []
            spoken = [(x0, x1) for x0, x1, t in tier if t.strip()]
            if spoken:
                t_rel = times - times[0]
                speech = (t_rel >= spoken[0][0]) & (t_rel < spoken[-1][1])
            ph = [(x0, x1, re.sub(r"\d", "", t)) for x0, x1, t in tg.get("phones", [])]
            for i, (x0, x1, t) in enumerate(ph):
                if t not in VOWELS:
                    continue
                nb = [ph[j][2] for j in (i - 1, i + 1) if 0 <= j < len(ph)]
                if not any(n in ("P", "B", "M") for n in nb):
                    continue
                f = int(round(0.5 * (x0 + x1) * a.rate))
                if f >= len(w):
                    continue
                vowels_pbm += 1
                if lip is not None:
                    closed = lip[0] + w[f] @ lip[1] <= 0.2
                else:
                    closed = w[f, IDX["mouthclose"]] >= w[f, IDX["jawopen"]] - 0.03
                vowels_closed += int(closed)
        jaw = w[:, IDX["jawopen"]]
        d = np.abs(np.diff(jaw))
        sp = speech[1:] & speech[:-1]
        speech_d.append(d[sp] if sp.any() else d)
        std = w[:, present].std(0)
        const_frac.append(float((std < 0.01).mean()))
        if rot is not None:
            yaw_std.append(float(rot[:, 3].std()))
        else:
            yaw_std.append(0.0)
        b = events(w[:, IDX["eyeblinkleft"]], 0.5, 0.3)
        blink_n += len(b)
        s["blinks"] += len(b)
        intervals += list(np.diff(times[b])) if len(b) > 1 else []
        brow = np.maximum(w[:, IDX["browinnerup"]], 0.5 * (w[:, IDX["browouterupleft"]] + w[:, IDX["browouterupright"]]))
        med = np.median(brow)
        e = events(brow, med + 0.1, med + 0.05)
        brow_n += len(e)
        s["brows"] += len(e)

    W = np.concatenate(all_w)
    jaw, close = W[:, IDX["jawopen"]], W[:, IDX["mouthclose"]]
    D = np.concatenate(speech_d)
    res = {}
    res["takes"] = len(all_w)
    res["minutes"] = minutes
    res["close_gt_jaw"] = 100.0 * float((close > jaw + 0.05).mean())
    res["corr_jaw_close"] = float(np.corrcoef(jaw, close)[0, 1]) if jaw.std() > 0 and close.std() > 0 else 0.0
    if lip is not None:
        gap = lip[0] + W @ lip[1]
        res["lip_gap_p1"] = float(np.percentile(gap, 1))
        res["lip_gap_min"] = float(gap.min())
    res["blinks_per_min"] = blink_n / minutes
    if intervals:
        iv = np.array(intervals)
        # "Exactly the minimum": the same number of frames as the shortest interval.
        res["blink_min_interval_share"] = 100.0 * float((iv <= iv.min() + 0.5 / a.rate).mean())
        res["blink_interval_cv"] = float(iv.std() / iv.mean())
        res["blink_interval_skew"] = skew(iv)
        res["blink_intervals"] = len(iv)
    res["jaw_speed_median"] = float(np.median(D))
    res["jaw_speed_p99"] = float(np.percentile(D, 99))
    res["const_channels"] = 100.0 * float(np.mean(const_frac))
    res["pucker_std"] = float(W[:, IDX["mouthpucker"]].std())
    res["funnel_std"] = float(W[:, IDX["mouthfunnel"]].std())
    res["press_left_mean"] = float(W[:, IDX["mouthpressleft"]].mean())
    res["brow_raises_per_min"] = brow_n / minutes
    res["eye_yaw_std"] = float(np.mean(yaw_std))
    if vowels_pbm:
        res["closed_vowels_pbm"] = 100.0 * vowels_closed / vowels_pbm
    subj = {k: {"blinks_per_min": v["blinks"] / v["minutes"], "brow_raises_per_min": v["brows"] / v["minutes"]}
            for k, v in sorted(by_subject.items()) if v["minutes"] > 0}
    if subj:
        res["brow_raises_take_max"] = max(v["brow_raises_per_min"] for v in subj.values())
    # The subjects' own blink rates (synth corpora).
    styles = {}
    sy = os.path.join(a.dir, "subjects.yaml")
    if os.path.isfile(sy):
        try:
            import yaml
            doc = yaml.safe_load(open(sy))
            styles = {k: v.get("blink_rate") for k, v in (doc.get("subjects") or {}).items()}
        except Exception:  # noqa: BLE001 (a user's folder may hold another subjects.yaml)
            styles = {}
    for k, v in subj.items():
        if k in styles and styles[k]:
            v["style_blink_rate"] = styles[k]

    print(f"{res['takes']} takes, {minutes:.2f} min, viewed at {a.rate:g} Hz"
          + ("" if lip is not None else " (no ICT rig: lip-gap statistics skipped)"))
    print()
    print("| statistic | real captures | synthetic before | target | this corpus | ok |")
    print("|---|---|---|---|---|---|")
    for key, label, real, before, target, check in TARGETS:
        if key not in res or res[key] is None or (isinstance(res[key], float) and math.isnan(res[key])):
            print(f"| {label} | {real} | {before} | {target} | n/a | |")
            continue
        v = res[key]
        ok = "" if check is None else ("yes" if check(v) else "NO")
        if key.startswith("blink_") and key != "blinks_per_min" and res.get("blink_intervals", 0) < 20:
            ok = f"n/a: {res.get('blink_intervals', 0)} intervals inside takes"
        print(f"| {label} | {real} | {before} | {target} | {v:.4g} | {ok} |")
    print()
    print("| subject | blinks/min | style blink_rate | brow raises/min |")
    print("|---|---|---|---|")
    for k, v in subj.items():
        print(f"| {k} | {v['blinks_per_min']:.1f} | {v.get('style_blink_rate', '-')} | {v['brow_raises_per_min']:.1f} |")
    res["subjects"] = subj
    if a.json:
        json.dump(res, open(a.json, "w"), indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
