#!/usr/bin/python3
"""NumPy oracle of evaluation/metrics.h, written independently from the definitions in
shared/reference/metrics.md (§0, §2-§6: MVE, LVE, FDD, MEE, CE, Diversity), in float64.
Used by tests/unit/evaluation/test_metrics.cpp.

    metrics_oracle.py DIR
        DIR/case.json: {"sequences": [{"gt": "gt0.npy", "pred": "pred0.npy", "order": [..] | null}, ...],
                        "lips": [...], "upper": [...], "pairs": 5, "lip_error": "max_squared" | "meshtalk"}
        gt [T_gt, V*3] float32, pred [K, T_pred, V*3] float32; order: the shuffled sample order of the
        paired Diversity (A = first `pairs`, B = the rest), taken from the C++ side because its RNG is
        not numpy's.
        Writes DIR/oracle.json: per sequence {MVE, LVE, FDD, MEE, CE, Div, DivAll, best} (frame means of
        that sequence), and pooled {MVE, LVE, MEE, CE} (frame-weighted), FDD, FDD_abs, Div, DivAll
        (sequence means), and the per-sequence-averaged {MVE, LVE, MEE, CE}.
Exit code 77 when numpy cannot be imported.
"""
import json
import os
import sys

try:
    import numpy as np
except ImportError as e:  # the C++ test skips on exit code 77
    print("metrics_oracle: %s" % e)
    sys.exit(77)


def per_vertex(x):
    """[..., V*3] -> [..., V, 3] as float64."""
    x = np.asarray(x, dtype=np.float64)
    return x.reshape(x.shape[:-1] + (-1, 3))


def lip_errors(gt, pred, lips, mode):
    """Per-frame lip error, gt/pred [T, V, 3] -> [T]."""
    g = gt[:, lips, :]
    p = pred[:, lips, :]
    if mode == "meshtalk":
        g = g - g.mean(axis=1, keepdims=True)
        p = p - p.mean(axis=1, keepdims=True)
        return np.sqrt(((g - p) ** 2).sum(axis=2)).max(axis=1)
    return ((g - p) ** 2).sum(axis=2).max(axis=1)


def mean_distance(a, b):
    """d(P, Q): mean over frames and vertices of the L2 distance, a/b [T, V, 3]."""
    return np.sqrt(((a - b) ** 2).sum(axis=2)).mean()


def dynamics(m, upper):
    """Mean over upper vertices of the population std over time of the squared displacement."""
    q = (m[:, upper, :] ** 2).sum(axis=2)  # [T, |U|]
    return q.std(axis=0).mean()  # numpy std: ddof = 0


def main():
    d = sys.argv[1]
    case = json.load(open(os.path.join(d, "case.json")))
    lips = np.array(case["lips"], dtype=np.int64)
    upper = np.array(case["upper"], dtype=np.int64)
    pairs = int(case.get("pairs", 5))
    mode = case.get("lip_error", "max_squared")
    out = {"sequences": []}
    pooled = {"MVE": 0.0, "LVE": 0.0, "MEE": 0.0, "CE": 0.0}
    seqmean = {"MVE": 0.0, "LVE": 0.0, "MEE": 0.0, "CE": 0.0}
    frames = 0
    fdd, fdd_abs, div, div_all = [], [], [], []
    for s in case["sequences"]:
        gt = per_vertex(np.load(os.path.join(d, s["gt"])))
        pred = per_vertex(np.load(os.path.join(d, s["pred"])))
        if pred.ndim == 3:
            pred = pred[None]
        T = min(gt.shape[0], pred.shape[1])  # truncate both to the shorter
        gt = gt[:T]
        pred = pred[:, :T]
        K = pred.shape[0]
        mve_t = np.sqrt(((gt - pred[0]) ** 2).sum(axis=2)).mean(axis=1)
        lve_k = np.stack([lip_errors(gt, pred[k], lips, mode) for k in range(K)])  # [K, T]
        mee_t = lip_errors(gt, pred.mean(axis=0), lips, mode)
        totals = lve_k.sum(axis=1)
        best = 0
        for k in range(1, K):
            if totals[k] < totals[best]:
                best = k
        ce_t = lve_k[best]
        r = {"frames": T, "MVE": mve_t.mean(), "LVE": lve_k[0].mean(), "MEE": mee_t.mean(), "CE": ce_t.mean(),
             "best": best}
        r["FDD"] = dynamics(gt, upper) - dynamics(pred[0], upper)
        if s.get("order") is not None:
            o = s["order"]
            a, b = o[:pairs], o[pairs:]
            r["Div"] = float(np.mean([mean_distance(pred[a[i]], pred[b[i]]) for i in range(pairs)]))
            div.append(r["Div"])
        if K > 1:
            r["DivAll"] = float(np.mean([mean_distance(pred[i], pred[j]) for i in range(K) for j in range(i + 1, K)]))
            div_all.append(r["DivAll"])
        for key, v in (("MVE", mve_t), ("LVE", lve_k[0]), ("MEE", mee_t), ("CE", ce_t)):
            pooled[key] += v.sum()
            seqmean[key] += v.mean()
        frames += T
        fdd.append(r["FDD"])
        fdd_abs.append(abs(r["FDD"]))
        out["sequences"].append({k: (float(v) if not isinstance(v, int) else v) for k, v in r.items()})
    n = len(case["sequences"])
    out["pooled"] = {k: float(v / frames) for k, v in pooled.items()}
    out["per_sequence_mean"] = {k: float(v / n) for k, v in seqmean.items()}
    out["FDD"] = float(np.mean(fdd))
    out["FDD_abs"] = float(np.mean(fdd_abs))
    out["Div"] = float(np.mean(div)) if div else None
    out["DivAll"] = float(np.mean(div_all)) if div_all else None
    json.dump(out, open(os.path.join(d, "oracle.json"), "w"), indent=1)


if __name__ == "__main__":
    main()
