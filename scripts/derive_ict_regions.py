#!/usr/bin/python3
"""Derive the vertex regions of the ICT-FaceKit head and write datasets/rigs/ict_facekit_regions.txt.

Usage: /usr/bin/python3 scripts/derive_ict_regions.py [ICT_DIR] [OUT]
  ICT_DIR defaults to ../shared/ict-facekit, OUT to datasets/rigs/ict_facekit_regions.txt.

The ICT upstream documentation gives index ranges for the mesh parts (face area 0-9408, head and
neck 9409-11247, mouth socket 11248-13293, eye sockets 13294-14061, gums and tongue 14062-17038,
teeth 17039-21450, eyeballs 21451-24590). The metric regions inside the face area are derived from
the 68 Multi-PIE landmarks in vertex_indices.json and from how far the expression shapes move each
vertex (all distances in centimetres, y up, the face looks along +z, +x = subject's left):

  lips       face-area vertices inside an ellipse around the outer-lip landmarks 48-59 (half axes:
             the landmarks' half extent + LIP_PAD_X in x, + LIP_PAD_Y in y) whose largest displacement
             under the lip shapes (LIP_SHAPES: mouthClose, mouthFunnel, mouthPucker, mouthRollLower/Upper,
             mouthPress_L/R, mouthLowerDown_L/R, mouthUpperUp_L/R, mouthShrugLower/Upper) is at least
             LIP_MOTION x the 99th percentile of that displacement over the face area.
  upper_face FDD-style forehead + eye region: face-area vertices above the lower eyelids (mean y of
             landmarks 40, 41, 46, 47) minus UPPER_MARGIN, in front of the ears (z > landmark-eye z
             minus UPPER_DEPTH).
  eyes       face-area vertices whose eyeBlink_L/R displacement is at least EYE_MOTION cm
             (the eyelids); eye_left / eye_right split them by the sign of x.
  nose       face-area vertices within NOSE_RADIUS (in x) of the nose landmarks 27-35 and between
             the bridge (landmark 27) and the nose base (landmark 33 minus 0.3 cm), in front of the
             cheeks (z above the landmark-33 z minus NOSE_DEPTH).
  lower_face face-area vertices below the nose base (landmark 33), excluding nothing.
  back_head  head-and-neck vertices (9409-11247) above the chin (landmark 8); neck = the rest.
  face, narrow_face, mouth_socket, gums_tongue, teeth, eyeballs: the documented ranges.
"""
import json
import os
import sys

import numpy as np

LIP_MOTION = 0.12
LIP_SCALE_X, LIP_PAD_X = 1.0, 0.5
LIP_SCALE_Y, LIP_PAD_Y = 1.0, 0.6
UPPER_MARGIN = 0.3
UPPER_DEPTH = 6.0
EYE_MOTION = 0.15
NOSE_RADIUS = 1.6
NOSE_DEPTH = 2.5

RANGES = {
    "face": (0, 9408),
    "narrow_face": (0, 6705),
    "mouth_socket": (11248, 13293),
    "gums_tongue": (14062, 17038),
    "teeth": (17039, 21450),
    "eyeballs": (21451, 24590),
}
LIP_SHAPES = ["mouthClose", "mouthFunnel", "mouthPucker", "mouthRollLower", "mouthRollUpper", "mouthPress_L",
              "mouthPress_R", "mouthLowerDown_L", "mouthLowerDown_R", "mouthUpperUp_L", "mouthUpperUp_R",
              "mouthShrugLower", "mouthShrugUpper"]


def read_vertices(path):
    rows = [line.split()[1:4] for line in open(path) if line.startswith("v ")]
    return np.array(rows, dtype=np.float64)


def encode(regions, header):
    out = ["# " + line if line else "#" for line in header.splitlines()]
    for name in sorted(regions):
        v = sorted(int(i) for i in regions[name])
        parts, i = [], 0
        while i < len(v):
            j = i
            while j + 1 < len(v) and v[j + 1] == v[j] + 1:
                j += 1
            parts.append(str(v[i]) if j == i else "%d-%d" % (v[i], v[j]))
            i = j + 1
        out.append(name + ": " + " ".join(parts))
    return "\n".join(out) + "\n"


def main():
    ict = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..", "..", "shared", "ict-facekit")
    out = sys.argv[2] if len(sys.argv) > 2 else os.path.join(os.path.dirname(__file__), "..", "datasets", "rigs",
                                                             "ict_facekit_regions.txt")
    neutral = read_vertices(os.path.join(ict, "generic_neutral_mesh.obj"))
    assert neutral.shape[0] == 26719, neutral.shape
    lm_idx = json.load(open(os.path.join(ict, "vertex_indices.json")))["idx_to_landmark_verts"]
    lm = neutral[lm_idx]
    face = np.arange(0, 9409)
    P = neutral[face]

    def motion(names):
        m = np.zeros(len(face))
        for n in names:
            d = read_vertices(os.path.join(ict, n + ".obj"))[face] - P
            m = np.maximum(m, np.linalg.norm(d, axis=1))
        return m

    regions = {
k: list(range(a, b + 1)) for k, (a, b) in RANGES.items()}

#Lips.
    outer = lm[48:60]
    c = outer.mean(0)
    hx = (outer[:, 0].max() - outer[:, 0].min()) / 2 * LIP_SCALE_X + LIP_PAD_X
    hy = (outer[:, 1].max() - outer[:, 1].min()) / 2 * LIP_SCALE_Y + LIP_PAD_Y
    inside = ((P[:, 0] - c[0]) / hx) ** 2 + ((P[:, 1] - c[1]) / hy) ** 2 <= 1
    lipm = motion(LIP_SHAPES)
    thr = LIP_MOTION * np.percentile(lipm, 99)
    regions["lips"] = face[inside & (lipm >= thr)].tolist()

#Upper face(forehead + eyes).
    y_lids = lm[[40, 41, 46, 47], 1].mean()
    z_eyes = lm[36:48, 2].mean()
    regions["upper_face"] = face[(P[:, 1] > y_lids - UPPER_MARGIN) & (P[:, 2] > z_eyes - UPPER_DEPTH)].tolist()

#Eyelids.
    eyem = motion(["eyeBlink_L", "eyeBlink_R"])
    lids = eyem >= EYE_MOTION
    regions["eyes"] = face[lids].tolist()
    regions["eye_left"] = face[lids & (P[:, 0] > 0)].tolist()
    regions["eye_right"] = face[lids & (P[:, 0] < 0)].tolist()

#Nose.
    nose_lm = lm[27:36]
    near = np.abs(P[:, 0] - nose_lm[:, 0].mean()) < NOSE_RADIUS
    band = (P[:, 1] < lm[27, 1]) & (P[:, 1] > lm[33, 1] - 0.3)
    front = P[:, 2] > lm[33, 2] - NOSE_DEPTH
    regions["nose"] = face[near & band & front].tolist()

    regions["lower_face"] = face[P[:, 1] < lm[33, 1]].tolist()

    head = np.arange(9409, 11248)
    above_chin = neutral[head, 1] > lm[8, 1]
    regions["back_head"] = head[above_chin].tolist()
    regions["neck"] = head[~above_chin].tolist()

#Lip-sync sets (evaluation/lipsync.h): the inner-lip landmarks and the outer mouth corners.
    regions["lip_inner_upper"] = sorted(lm_idx[i] for i in (61, 62, 63))
    regions["lip_inner_lower"] = sorted(lm_idx[i] for i in (65, 66, 67))
    left, right = (54, 48) if lm[54, 0] > lm[48, 0] else (48, 54)
    regions["mouth_corner_left"] = [lm_idx[left]]
    regions["mouth_corner_right"] = [lm_idx[right]]

    lips, upper = set(regions["lips"]), set(regions["upper_face"])
    assert not lips & upper, "lips and upper_face overlap"
    header = ("ICT-FaceKit vertex regions (26,719-vertex head), written by scripts/derive_ict_regions.py.\n"
              "Format: one region per line, `name: indices`, a-b = inclusive range, 0-based full-mesh indices.\n"
              "Derivation (see the script for the exact rule and constants):\n"
              "  lips: face-area (0-9408) vertices in an ellipse around the outer-lip landmarks 48-59\n"
              "        (half axes = landmark half extent + %.1f cm in x, + %.1f cm in y) that move at least\n"
              "        %.2f x the 99th percentile of the largest displacement under the lip shapes\n"
              "        (mouthClose/Funnel/Pucker/RollLower/RollUpper/Press/LowerDown/UpperUp/Shrug).\n"
              "  upper_face: face-area vertices above the lower eyelids (mean y of landmarks 40,41,46,47)\n"
              "        minus %.1f cm and less than %.1f cm behind the eye landmarks (forehead + eyes, FDD-style).\n"
              "  eyes / eye_left / eye_right: face-area vertices that eyeBlink_L/R moves >= %.2f cm.\n"
              "  nose: within %.1f cm (x) of the nose landmarks 27-35, from the bridge to the nose base.\n"
              "  lower_face: face-area vertices below the nose base (landmark 33).\n"
              "  back_head / neck: head-and-neck range 9409-11247 above / below the chin (landmark 8).\n"
              "  lip_inner_upper / lip_inner_lower: inner-lip landmarks 61-63 / 65-67 (lip-sync gap);\n"
              "        mouth_corner_left / mouth_corner_right: outer corners 54 / 48 (+x = the head's left).\n"
              "  face 0-9408, narrow_face 0-6705, mouth_socket, gums_tongue, teeth, eyeballs: upstream ranges.\n"
              "Sizes: %s"
              % (LIP_PAD_X, LIP_PAD_Y, LIP_MOTION, UPPER_MARGIN, UPPER_DEPTH, EYE_MOTION, NOSE_RADIUS,
                 ", ".join("%s %d" % (k, len(v)) for k, v in sorted(regions.items()))))
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        f.write(encode(regions, header))
    for k, v in sorted(regions.items()):
        print("%-12s %6d" % (k, len(v)))


if __name__ == "__main__":
    main()
