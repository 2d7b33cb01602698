#!/usr/bin/python3
"""Shaded previews of rig poses (a tiny numpy z-buffer rasteriser; PNG written by hand).

1. Dump poses:  PHONEMENET_RIG_PREVIEW_DIR=/tmp/rigprev [PHONEMENET_RIG_PREVIEW_RIG=DIR|procedural] \\
                  build/<you>/bin/unit_datasets --gtest_filter=ProceduralRig.WritesPreviewMeshesWhenAsked
   (writes faces.npy [F,3|4], labels.npy [V] (0 skin, 1 eyeballs, 2 mouth interior, 3 tongue, 4 lips,
   5 upper face)
   and one <pose>.npy [V,3] per pose).
2. Render:      /usr/bin/python3 scripts/render_rig_preview.py /tmp/rigprev [--size 384] [--regions]
                  [--only neutral,jawOpen]
   (--regions paints the lips red and the upper face blue; --only renders some poses)
   writes <pose>_front.png and <pose>_side.png (30 degrees yaw) beside them, plus contact.png
   (all poses in a grid, front row over side row).
   --crop mouth frames the mouth (from the lip-coloured vertices) instead of the whole face.

Poses from Live Link Face takes on the ICT-FaceKit rig (no C++ needed):
   /usr/bin/python3 scripts/render_rig_preview.py --from-llf /tmp/poses ../shared/ict-facekit \
       before_B=old/S01/sent_0001.csv@0.52 after_B=new/S01/sent_0001.csv@0.52 ...
   writes faces.npy, labels.npy (from datasets/rigs/ict_facekit_regions.txt), neutral.npy and one
   NAME.npy per NAME=CSV@SECONDS (the row nearest that time, the rig applied linearly), then render
   with `--crop mouth`.
"""
import glob
import os
import struct
import sys
import zlib

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from arkit_names import ARKIT  # noqa: E402

ALBEDO = np.array([[0.86, 0.70, 0.60],   # skin
                   [0.95, 0.95, 0.93],   # eyeball (iris painted below)
                   [0.35, 0.08, 0.10],   # mouth interior
                   [0.85, 0.40, 0.45],   # tongue
                   [0.80, 0.45, 0.45],   # lips
                   [0.86, 0.70, 0.60],   # upper face (blue with --regions)
                   [0.97, 0.96, 0.90]])  # teeth


def write_png(path, rgb):
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")
    open(path, "wb").write(png)


def triangles(faces):
    if faces.shape[1] == 3:
        return faces
    tris = []
    for k in range(1, faces.shape[1] - 1):
        t = faces[:, [0, k, k + 1]]
        tris.append(t[(t >= 0).all(1)])
    return np.concatenate(tris)


def render(verts, tris, colors, size, yaw_deg, bounds):
    a = np.radians(yaw_deg)
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    p = verts @ R.T
    (x0, x1), (y0, y1) = bounds
    scale = (size - 8) / max(x1 - x0, y1 - y0)
    px = (p[:, 0] - (x0 + x1) / 2) * scale + size / 2
    py = size / 2 - (p[:, 1] - (y0 + y1) / 2) * scale
    pz = p[:, 2]
    zbuf = np.full((size, size), -np.inf)
    img = np.zeros((size, size, 3))
    img[:] = (0.18, 0.2, 0.24)
    light = np.array([-0.4, 0.5, 0.75])
    light /= np.linalg.norm(light)
    # Only the triangles that touch the frame.
    tx, ty = px[tris], py[tris]
    keep = (tx.max(1) >= 0) & (tx.min(1) < size) & (ty.max(1) >= 0) & (ty.min(1) < size)
    tris = tris[keep]
    v0, v1, v2 = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    n = np.cross(v1 - v0, v2 - v0)
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    n[n[:, 2] < 0] *= -1  # two-sided
    shade = 0.25 + 0.75 * np.clip(n @ light, 0, 1)
    for t in range(len(tris)):
        i, j, k = tris[t]
        xs, ys = np.array([px[i], px[j], px[k]]), np.array([py[i], py[j], py[k]])
        bx0, bx1 = int(max(np.floor(xs.min()), 0)), int(min(np.ceil(xs.max()), size - 1))
        by0, by1 = int(max(np.floor(ys.min()), 0)), int(min(np.ceil(ys.max()), size - 1))
        if bx1 < bx0 or by1 < by0:
            continue
        gx, gy = np.meshgrid(np.arange(bx0, bx1 + 1) + 0.5, np.arange(by0, by1 + 1) + 0.5)
        d = (ys[1] - ys[2]) * (xs[0] - xs[2]) + (xs[2] - xs[1]) * (ys[0] - ys[2])
        if abs(d) < 1e-12:
            continue
        w0 = ((ys[1] - ys[2]) * (gx - xs[2]) + (xs[2] - xs[1]) * (gy - ys[2])) / d
        w1 = ((ys[2] - ys[0]) * (gx - xs[2]) + (xs[0] - xs[2]) * (gy - ys[2])) / d
        w2 = 1 - w0 - w1
        inside = (w0 >= -1e-6) & (w1 >= -1e-6) & (w2 >= -1e-6)
        if not inside.any():
            continue
        z = w0 * pz[i] + w1 * pz[j] + w2 * pz[k]
        sub = zbuf[by0:by1 + 1, bx0:bx1 + 1]
        upd = inside & (z > sub)
        sub[upd] = z[upd]
        c = (w0[..., None] * colors[i] + w1[..., None] * colors[j] + w2[..., None] * colors[k]) * shade[t]
        img[by0:by1 + 1, bx0:bx1 + 1][upd] = c[upd]
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def read_obj(path):
    verts, faces = [], []
    for line in open(path):
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            faces.append([int(x.split("/")[0]) - 1 for x in line.split()[1:]])
    k = max(len(f) for f in faces) if faces else 3
    faces = np.array([f + [-1] * (k - len(f)) for f in faces], dtype=np.int64)
    return np.array(verts, dtype=np.float64), faces


def ict_regions(nverts):
    """Labels from datasets/rigs/ict_facekit_regions.txt (0 skin, 1 eyeballs, 2 mouth, 3 gums/tongue, 4 lips, 6 teeth)."""
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "datasets", "rigs", "ict_facekit_regions.txt")
    labels = np.zeros(nverts, dtype=np.int64)
    code = {"eyeballs": 1, "mouth_socket": 2, "gums_tongue": 3, "lips": 4, "teeth": 6}
    for line in open(path):
        if line.startswith("#") or ":" not in line:
            continue
        name, rest = line.split(":", 1)
        if name.strip() not in code:
            continue
        for tok in rest.split():
            a, _, b = tok.partition("-")
            labels[int(a):int(b or a) + 1] = code[name.strip()]
    return labels


def from_llf(out, rig_dir, specs):
    """Writes ICT poses of LLF rows (NAME=CSV@SECONDS) for rendering."""
    neutral, faces = read_obj(os.path.join(rig_dir, "generic_neutral_mesh.obj"))
    deltas = {}

    def delta(name):
        if name not in deltas:
            base = name[:-4] if name.endswith("Left") else name[:-5] if name.endswith("Right") else name
            suffix = "_L" if name.endswith("Left") else "_R" if name.endswith("Right") else ""
            files = [os.path.join(rig_dir, base + suffix + ".obj")]
            if not os.path.isfile(files[0]):
                files = [os.path.join(rig_dir, name + s + ".obj") for s in ("_L", "_R")]
            d = np.zeros_like(neutral)
            for f in files:
                if os.path.isfile(f):
                    d += read_obj(f)[0] - neutral
            deltas[name] = d
        return deltas[name]

    os.makedirs(out, exist_ok=True)
    np.save(os.path.join(out, "faces.npy"), faces)
    np.save(os.path.join(out, "labels.npy"), ict_regions(len(neutral)))
    np.save(os.path.join(out, "neutral.npy"), neutral)
    for spec in specs:
        name, rest = spec.split("=", 1)
        csv, _, sec = rest.rpartition("@")
        rows = [l.strip().split(",") for l in open(csv)]
        header = [h.lower() for h in rows[0]]
        data = rows[1:]
        tc = []
        for r in data:
            h, m, s_, f = r[0].split(":")
            tc.append(int(h) * 3600 + int(m) * 60 + int(s_) + float(f) / 60.0)
        i = int(np.argmin(np.abs(np.array(tc) - tc[0] - float(sec))))
        v = neutral.copy()
        for k, n in enumerate(ARKIT):
            if n.lower() in header:
                w = float(data[i][header.index(n.lower())])
                if w != 0:
                    v += w * delta(n)
        np.save(os.path.join(out, name + ".npy"), v.astype(np.float32))
        print(name, "row", i)


def main():
    if sys.argv[1] == "--from-llf":
        from_llf(sys.argv[2], sys.argv[3], sys.argv[4:])
        return
    d = sys.argv[1]
    size = int(sys.argv[sys.argv.index("--size") + 1]) if "--size" in sys.argv else 384
    faces = triangles(np.load(os.path.join(d, "faces.npy")))
    labels = np.load(os.path.join(d, "labels.npy"))
    neutral = np.load(os.path.join(d, "neutral.npy"))
    albedo = ALBEDO.copy()
    if "--regions" in sys.argv:
        albedo[4] = (0.9, 0.2, 0.2)
        albedo[5] = (0.45, 0.6, 0.95)
    colors = albedo[labels].copy()
#Irises : eyeball vertices facing forward(per eyeball, from the neutral pose).
    for side in (1, -1):
        e = (labels == 1) & (np.sign(neutral[:, 0]) == side)
        if e.any():
            c = neutral[e].mean(0)
            u = neutral[e] - c
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            ids = np.nonzero(e)[0]
            colors[ids[u[:, 2] > 0.93]] = (0.05, 0.05, 0.05)
            colors[ids[(u[:, 2] > 0.8) & (u[:, 2] <= 0.93)]] = (0.25, 0.45, 0.65)
#Show the face(the masked / front part); frame by the neutral's front.
    lo, hi = neutral.min(0), neutral.max(0)
    bounds = ((lo[0] - 1, hi[0] + 1), (lo[1] - 1, hi[1] + 1))
    side_bounds = bounds
    if "--crop" in sys.argv and sys.argv[sys.argv.index("--crop") + 1] == "mouth" and (labels == 4).any():
        lips = neutral[labels == 4]
        half = 0.75 * max(np.ptp(lips[:, 0]), np.ptp(lips[:, 1]))

        def around(yaw):
            a = np.radians(yaw)
            c = lips.mean(0)
            x = np.cos(a) * c[0] + np.sin(a) * c[2]
            return ((x - half, x + half), (c[1] - half, c[1] + half))

        bounds, side_bounds = around(0), around(35)
    poses = sorted(p for p in glob.glob(os.path.join(d, "*.npy")) if os.path.basename(p) not in ("faces.npy", "labels.npy"))
    poses.sort(key=lambda p: (os.path.basename(p) != "neutral.npy", p))
    if "--only" in sys.argv:
        keep = sys.argv[sys.argv.index("--only") + 1].split(",")
        poses = [p for p in poses if os.path.basename(p)[:-4] in keep]
    fronts, sides = [], []
    for p in poses:
        name = os.path.basename(p)[:-4]
        v = np.load(p)
        f = render(v, faces, colors, size, 0, bounds)
        s = render(v, faces, colors, size, 35, side_bounds)
        write_png(os.path.join(d, name + "_front.png"), f)
        write_png(os.path.join(d, name + "_side.png"), s)
        fronts.append(f)
        sides.append(s)
        print(name)
    write_png(os.path.join(d, "contact.png"), np.concatenate([np.concatenate(fronts, 1), np.concatenate(sides, 1)], 0))


if __name__ == "__main__":
    main()
