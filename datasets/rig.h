#pragma once
/// Blendshape rigs: a neutral mesh plus one delta field per ARKit shape, restricted to a
/// vertex mask, and named vertex regions (lips, upper face, eyes, back of head) for metrics.
///
/// A rig turns ARKit weights into vertex offsets with ONE matrix product:
///   deltas [T, Vm*3] = weights [T, 52] x basis [52, Vm*3]
/// where Vm is the number of masked vertices (the face area; the back of the head and the
/// inner mouth / eyeball geometry of a full head are excluded, as in the paper). `apply()`
/// scatters the masked deltas onto the full neutral mesh and returns absolute positions.
///
/// Three sources (`BlendshapeRig::load(spec)` picks by the spec):
///   "procedural"       a deterministic parametric head built in code (no files needed).
///   an ICT-FaceKit dir `generic_neutral_mesh.obj` + `<name>.obj` targets (ARKit names with
///                      _L/_R). browInnerUp_L/_R and cheekPuff_L/_R are both driven by the one
///                      ARKit weight (their deltas are summed); tongueOut is absent. Mask: the
///                      ICT "full face area", vertices 0..9408 (9,409 vertices). Regions: the
///                      embedded file datasets/rigs/ict_facekit_regions.txt (lips, upper_face,
///                      eyes, eye_left, eye_right, nose, lower_face, back_head, neck, face,
///                      narrow_face, mouth_socket, gums_tongue, teeth, eyeballs; derived by
///                      scripts/derive_ict_regions.py, see the file's comment block).
///   a manifest .yaml   see `from_manifest` below.
///
/// Regions file format (plain text, UTF-8):
///   # comment (whole line; blank lines ignored)
///   lips: 12 13 14 100-120 ...
///   upper_face: 0-311 400 ...
/// One region per `name:` line; `a-b` is an inclusive index range; indices are FULL-mesh,
/// 0-based. A name may repeat on later lines to continue a long list (entries are appended).
/// Names are [A-Za-z0-9_]+. Indices must be in [0, V) and unique within a region.
/// Index lists are sorted ascending on load.
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace phonemenet {

/// Resolution and size of the procedural head. Units are centimetres (like ICT-FaceKit):
/// the head is about 16 cm wide, 23 cm tall, 19 cm deep, facing +z, y up, x to the
/// subject's left. Default resolution: 3,992 vertices (3,185 masked), 7,880 triangles.
struct ProceduralRigOptions {
  /// Rings from the crown to the bottom of the neck (>= 16).
  int64_t rings = 56;
  /// Vertices around each ring (>= 16, even).
  int64_t segments = 64;
  /// Uniform scale applied to the whole head (1 = the sizes above).
  double scale = 1.0;
};

/// Named vertex sets: name -> ascending int64 full-mesh indices.
using RegionMap = std::map<std::string, std::vector<int64_t>>;

/// Parses the regions text format above. `name` appears in messages; `num_vertices`
/// bounds the indices (FormatError "name:line: index 'x' out of range [0, V)").
RegionMap parse_regions(const std::string& text, const std::string& name, int64_t num_vertices);

/// Writes regions in the text format (ranges collapsed to a-b), after `header` comment lines
/// (each prefixed with "# ").
std::string encode_regions(const RegionMap& regions, const std::string& header = "");

class BlendshapeRig {
 public:
  /// "procedural" | an ICT-FaceKit folder | a manifest .yaml/.yml file.
  /// DataError when the spec is none of these (names the spec).
  static BlendshapeRig load(const std::string& spec);

  /// ICT-FaceKit folder (see the file comment). Reads the 54 OBJs in parallel.
  /// DataError naming the file for a missing neutral, a vertex-count mismatch
  /// ("x.obj: 100 vertices but the neutral has 26719") or non-finite coordinates.
  static BlendshapeRig from_ict_folder(const std::string& dir);

  /// Rig manifest (strict keys; paths relative to the manifest's folder):
  ///   name: my_rig                  # optional; default: the file stem
  ///   neutral: neutral.obj          # required; .obj | .ply | .off
  ///   targets:                      # canonical ARKit camelCase names (arkit_names())
  ///     jawOpen: jawOpen.obj        #   absolute target mesh (delta = target - neutral)
  ///     mouthClose: close.npy       #   or a delta field .npy: [V, 3] or [Vm, 3] float32/float64
  ///     browInnerUp: [a.obj, b.obj] #   or a list: the deltas are summed
  ///   mask: "0-9408"                # optional; comma/space separated indices and a-b ranges;
  ///                                 # default: all vertices
  ///   regions: regions.txt          # optional regions file (format above); the lip-sync
  ///                                 # metrics use lip_inner_upper, lip_inner_lower,
  ///                                 # mouth_corner_left, mouth_corner_right when all four are given
  ///   units: cm                     # optional length unit of the meshes: mm | cm | m (default: unknown)
  /// Shapes not listed are absent (zero basis rows, present=false).
  static BlendshapeRig from_manifest(const std::string& yaml_path);

  /// The built-in parametric head (3,992 vertices at the default resolution: skin with a
  /// mouth slit, eyeballs, mouth cavity, tongue) with all 52 shapes, built-in regions (lips,
  /// upper_face, lower_face, face, nose, eyes, eye_left, eye_right, eyeballs, tongue,
  /// mouth_interior, back_head, neck; lip_inner_upper / lip_inner_lower: the central half of the
  /// mouth slit's two copies; mouth_corner_left / mouth_corner_right: the lip-line vertex past
  /// each end of the slit) and a mask that drops back_head and neck.
  /// Deterministic: same options -> bit-identical tensors. ConfigError for bad options.
  static BlendshapeRig procedural(const ProceduralRigOptions& options = {});

  /// Builds a rig from parts (for converters and tests).
  ///   neutral [V, 3] float32; faces [F, k] int64 (may be undefined); mask [Vm] int64 ascending
  ///   unique in [0, V); basis [52, Vm*3] float32; present 52 flags (absent rows must be zero);
  ///   regions: full-mesh indices.
  static BlendshapeRig from_parts(std::string name, torch::Tensor neutral, torch::Tensor faces,
                                  torch::Tensor mask, torch::Tensor basis, std::vector<bool> present,
                                  RegionMap regions);

  /// "procedural", "ict_facekit", or the manifest's name.
  const std::string& name() const { return name_; }
  int64_t num_vertices() const { return neutral_.size(0); }
  int64_t num_masked_vertices() const { return mask_.size(0); }

  /// neutral [V, 3] float32, the full mesh.
  const torch::Tensor& neutral() const { return neutral_; }
  /// faces [F, k] int64 of the full mesh (k = largest face size, shorter faces padded with -1).
  const torch::Tensor& faces() const { return faces_; }
  /// mask [Vm] int64: ascending full-mesh indices of the animated vertices.
  const torch::Tensor& mask() const { return mask_; }
  /// basis [52, Vm*3] float32 (canonical ARKit order; row = x0 y0 z0 x1 y1 z1 ...);
  /// zero rows for absent shapes.
  const torch::Tensor& basis() const { return basis_; }
  /// 52 flags (canonical order): the rig has a target for the shape.
  const std::vector<bool>& present() const { return present_; }
  /// masked neutral [Vm*3] float32 (the template the models add deltas to).
  torch::Tensor masked_neutral() const;

  /// weights [T, 52] float -> deltas [T, Vm*3] float32, one GEMM (torch::mm).
  torch::Tensor deltas(const torch::Tensor& weights) const;
  /// weights [T, 52] -> absolute positions [T, V, 3] float32: neutral everywhere, plus the
  /// deltas on the masked vertices.
  torch::Tensor apply(const torch::Tensor& weights) const;
  /// masked deltas [T, Vm*3] -> absolute positions [T, V, 3] float32 (same scatter as apply).
  torch::Tensor apply_deltas(const torch::Tensor& deltas) const;

  /// Largest vertex displacement of each shape at weight 1: [52] float32 (0 for absent).
  torch::Tensor max_displacement() const;

  /// Region names, sorted.
  std::vector<std::string> region_names() const;
  bool has_region(const std::string& name) const;
  /// int64 FULL-mesh indices of a region ("lips", "upper_face", "eyes", "back_head", ...).
  /// DataError naming the rig, the region and the known names when absent.
  torch::Tensor region(const std::string& name) const;
  /// int64 indices into the masked list (0..Vm-1) of the region's vertices that are masked.
  torch::Tensor masked_region(const std::string& name) const;
  /// All regions (full-mesh indices).
  const RegionMap& regions() const { return regions_; }
  /// The regions file content (for writing next to a corpus); parse_regions reads it back.
  std::string regions_text() const;

  /// Length unit of the neutral mesh and the deltas: "cm" for ICT-FaceKit and the procedural head,
  /// the manifest's `units` ("" when not declared). Metrics report in these units, and in mm when
  /// mm_per_unit() > 0.
  const std::string& units() const { return units_; }
  /// Millimetres per unit: 1 (mm), 10 (cm), 1000 (m), 0 when unknown.
  double mm_per_unit() const;
  /// Declares the unit ("" | "mm" | "cm" | "m"; DataError naming the value otherwise).
  void set_units(const std::string& units);

 private:
  BlendshapeRig() = default;
  std::string name_;
  torch::Tensor neutral_, faces_, mask_, basis_;
  std::vector<bool> present_;
  RegionMap regions_;
  std::string units_;
};

}  // namespace phonemenet
