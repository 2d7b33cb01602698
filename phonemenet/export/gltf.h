#pragma once
/// glTF 2.0 binary (.glb) export of an ARKit animation on a blendshape rig: one mesh (the rig's
/// neutral, triangulated), one morph target per ARKit shape (52, canonical order, names in
/// mesh.extras.targetNames, which Blender and three.js use for the shape keys / morph dictionary;
/// shapes the rig lacks are zero targets), and one animation whose sampler drives the node's
/// "weights" at `fps` (input times t / fps, LINEAR). glTF has no audio: the WAV goes beside it.
/// Positions stay in rig units; the node's scale (default 0.01) turns centimetres into metres.
#include <torch/types.h>

#include <string>

#include "phonemenet/formats/glb.h"  // parse_glb, inspect_glb_bytes: the reader

namespace phonemenet {

class BlendshapeRig;

struct GlbOptions {
  double fps = 30;
  /// Uniform node scale (rig units -> metres; 0.01 for centimetre rigs).
  double scale = 0.01;
  /// Animation, mesh and node name.
  std::string name = "phonemenet";
};

/// The .glb bytes for weights [T, 52] (T >= 1, canonical ARKit order) on `rig` (which needs faces).
/// DataError for a rig without faces or weights of the wrong shape.
std::string encode_glb(const BlendshapeRig& rig, const torch::Tensor& weights,
                       const GlbOptions& options = {});
/// Writes encode_glb() to `path`.
void write_glb(const std::string& path, const BlendshapeRig& rig, const torch::Tensor& weights,
               const GlbOptions& options = {});

}  // namespace phonemenet
