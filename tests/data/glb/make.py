#!/usr/bin/env python3
"""Writes the hand-made .glb files beside this script (run it again to recreate them):

  tiny_morph.glb        one triangle, 2 morph targets, a 3-frame weights animation at 30 fps: the smallest
                        file `phonemenet view` accepts (the fuzzer's seed, tests/unit/formats/test_glb_reader.cpp)
  meshopt_fallback.glb  the same mesh laid out as gltfpack -c writes it: the positions' bufferView keeps its
                        bytes in extensions.EXT_meshopt_compression (buffer 0, the BIN chunk) and points at
                        buffer 1, a fallback buffer with no data (no uri, EXT_meshopt_compression.fallback).
                        The compressed bytes are placeholders, not a real meshopt stream: the reader refuses
                        the file before it would decode them.
"""
import json
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


def glb(doc, bin_bytes):
    j = json.dumps(doc, separators=(",", ":")).encode()
    j += b" " * (-len(j) % 4)
    bin_bytes += b"\0" * (-len(bin_bytes) % 4)
    total = 12 + 8 + len(j) + 8 + len(bin_bytes)
    out = struct.pack("<III", 0x46546C67, 2, total)
    out += struct.pack("<II", len(j), 0x4E4F534A) + j
    out += struct.pack("<II", len(bin_bytes), 0x004E4942) + bin_bytes
    return out


def f32(*v):
    return struct.pack("<%df" % len(v), *v)


def tiny(meshopt=False):
    positions = f32(0, 0, 0, 1, 0, 0, 0, 1, 0)
    target0 = f32(0, 0, 0, 0, 0, 0, 0, 0.5, 0)  # the top vertex up
    target1 = f32(0, 0, 0, 0.5, 0, 0, 0, 0, 0)  # the right vertex out
    times = f32(0, 1 / 30, 2 / 30)
    weights = f32(0, 0, 0.5, 0.25, 1, 0.5)  # [3 frames][2 targets]
    parts = [positions, target0, target1, times, weights]
    bin_bytes, views = b"", []
    for p in parts:
        views.append({"buffer": 0, "byteOffset": len(bin_bytes), "byteLength": len(p)})
        bin_bytes += p
    buffers = [{"byteLength": len(bin_bytes)}]
    doc = {
        "asset": {"version": "2.0", "generator": "tests/data/glb/make.py"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "tiny"}],
        "meshes": [{
            "name": "tiny",
            "primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 1}, {"POSITION": 2}]}],
            "extras": {"targetNames": ["up", "out"]},
        }],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]},
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [0, 0.5, 0]},
            {"bufferView": 2, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [0.5, 0, 0]},
            {"bufferView": 3, "componentType": 5126, "count": 3, "type": "SCALAR", "min": [0], "max": [2 / 30]},
            {"bufferView": 4, "componentType": 5126, "count": 6, "type": "SCALAR"},
        ],
        "bufferViews": views,
        "buffers": buffers,
        "animations": [{
            "name": "tiny",
            "samplers": [{"input": 3, "output": 4, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
        }],
    }
    if meshopt:
        compressed = bytes([0xA0]) + bytes(range(1, 20))  # placeholder payload
        doc["extensionsUsed"] = ["EXT_meshopt_compression"]
        views[0] = {
            "buffer": 1, "byteOffset": 0, "byteLength": len(positions), "byteStride": 12,
            "extensions": {"EXT_meshopt_compression": {
                "buffer": 0, "byteOffset": len(bin_bytes), "byteLength": len(compressed), "byteStride": 12,
                "count": 3, "mode": "ATTRIBUTES"}},
        }
        bin_bytes += compressed
        bin_bytes += b"\0" * (-len(bin_bytes) % 4)
        buffers[0]["byteLength"] = len(bin_bytes)
        buffers.append({"byteLength": len(positions), "extensions": {"EXT_meshopt_compression": {"fallback": True}}})
    return glb(doc, bin_bytes)


if __name__ == "__main__":
    for name, data in (("tiny_morph.glb", tiny()), ("meshopt_fallback.glb", tiny(meshopt=True))):
        with open(os.path.join(HERE, name), "wb") as f:
            f.write(data)
        print(name, len(data), "bytes")
