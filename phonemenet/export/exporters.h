#pragma once
/// Writing a predicted animation in every format a user might want, and reading those outputs (or a
/// corpus take) back for rendering.
///
/// Layout of an export directory (each file only when its format is asked for):
///   deltas.npy       [T, Vm*3] float32 masked vertex offsets (format npy)
///   vertices.npy     [T, V, 3] float32 absolute positions on the full mesh (npy)
///   faces.npy        [F, k] int64 (npy; with vertices.npy it is all `phonemenet render` needs)
///   render_faces.npy the faces `render` draws, when they differ (rig_render_faces; ICT-FaceKit)
///   mask.npy         [Vm] int64 full-mesh indices of the animated vertices (npy)
///   framing.npy      [N] int64 full-mesh indices the camera frames (npy; rig_framing_indices)
///   obj/frame_00000.obj ...   one mesh per frame with the rig's faces (obj); ply/ likewise (ply)
///   arkit.csv        Live Link Face CSV, 52 ARKit weights solved from the deltas (csv)
///   speech.wav       flite speech following the animation's phone timing exactly (wav)
///   animation.glb    glTF 2.0: neutral + 52 morph targets + a weights track at fps (glb)
///   video.mp4        H.264 render with speech.wav muxed in, and contact_sheet.png (mp4)
///   phones.TextGrid  words and phones tiers of the timing (whenever a timing is given)
#include <torch/types.h>

#include <string>
#include <vector>

#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/export/render.h"
#include "phonemenet/text/g2p.h"

namespace phonemenet {

class BlendshapeRig;

/// An output folder that appears complete or not at all: everything is written into a hidden
/// sibling (`.NAME.partial-PID`), and commit() swaps it into place (an earlier export of that name
/// is replaced whole, never mixed with the new files). Without commit() (an error), the partial
/// folder is removed. A process killed mid-way leaves only the hidden partial folder. Only an empty
/// folder or an earlier export may be replaced: one carrying the `.phonemenet-export` marker every
/// staged export writes, or (exports from before the marker) holding nothing but the layout's files
/// (obj/ and ply/ of frame_* files, utt*/ and sample*/ folders) with a deltas.npy or vertices.npy.
/// Anything else, or a symbolic link, is refused by the constructor before any work and again by
/// commit(): DataError naming the first stranger.
///
///   StagedDir out("demo/S01");  export_animation(out.path(), ...);  out.commit();
class StagedDir {
 public:
  explicit StagedDir(const std::string& final_dir);
  ~StagedDir();
  StagedDir(const StagedDir&) = delete;
  StagedDir& operator=(const StagedDir&) = delete;
  /// Where to write now.
  const std::string& path() const { return staging_; }
  /// `p` under path() rewritten under the final folder (for reports).
  std::string final_path(const std::string& p) const;
  /// Whether `path` lies in the final folder (an input that the commit would replace).
  bool contains(const std::string& path) const;
  /// Moves the folder into place. DataError naming the folder and the reason on failure.
  void commit();

 private:
  std::string final_, staging_;
  bool committed_ = false;
};

/// Every format name, in the order they are written: npy obj ply csv wav glb mp4.
const std::vector<std::string>& export_format_names();
/// Parses "npy,obj,csv" (or "all"); DataError naming an unknown format and listing the known ones.
std::vector<std::string> parse_export_formats(const std::string& comma_list);

/// One animation to export.
struct AnimationExport {
  /// deltas [T, Vm*3] float: offsets of the rig's masked vertices at `fps` (required, T >= 1).
  torch::Tensor deltas;
  /// weights [T, 52] float, optional: when given, csv and glb use them instead of solving.
  torch::Tensor weights;
  /// Phone timing (optional; needed for wav). Its frames are re-timed onto the T frames (see
  /// retime_to_frames), so the speech lasts exactly T / fps seconds.
  G2pResult timing;
  /// Panel label of the video.
  std::string label = "PhonemeNet";
};

struct ExportOptions {
  std::vector<std::string> formats = {"npy"};
  double fps = 30;
  /// ARKit solve for csv/glb when no weights are given (mild smoothing by default).
  ArkitSolveOptions solve = {0.02, 200, 1e-6};
  RenderOptions render;
  /// Keyframes on the contact sheet.
  int keyframes = 10;
};

struct ExportReport {
  std::vector<std::string> files;  ///< paths written (a mesh sequence counts as its folder)
  int64_t frames = 0;
  double seconds = 0;
  bool solved = false;     ///< ARKit weights were solved from the deltas
  ArkitSolveResult solve;  ///< the solve's weights and residual (when solved)
};

/// Writes the formats of `options` into `dir` (created). DataError for bad shapes, a format that
/// needs something missing (wav without a timing; obj/ply/glb/mp4 on a rig without faces), or
/// missing ffmpeg/OSMesa (naming the package to install).
ExportReport export_animation(const std::string& dir, const BlendshapeRig& rig, const AnimationExport& anim,
                              const ExportOptions& options = {});

/// The timing with phone boundaries moved onto frame boundaries: phone i starts at
/// sum(frames[0..i)) / fps; the last phone is stretched or cut so the total is `num_frames` / fps;
/// words follow their phones. frames is rewritten to match (sum = num_frames).
G2pResult retime_to_frames(const G2pResult& timing, int64_t num_frames, double fps);

/// The faces to draw for `rig` [F, k] int64: all of them, except on ICT-FaceKit, where the faces
/// touching vertices 24591.. (lacrimal fluid, eye blend/occlusion shells and eyelashes: transparent
/// layers in the upstream renders that an opaque shader draws as dark crescents) are left out.
torch::Tensor rig_render_faces(const BlendshapeRig& rig);

/// Full-mesh indices [N] int64 of the vertices the camera frames (see rig_framing).
torch::Tensor rig_framing_indices(const BlendshapeRig& rig);
/// The points the camera frames for `rig`: [N, 3] neutral positions of its "narrow_face" region
/// (ICT-FaceKit), else its "face" region, else the masked vertices.
torch::Tensor rig_framing(const BlendshapeRig& rig);

/// A render input: mesh frames at `fps`, optional phones and audio.
struct RenderInput {
  RenderTrack track;
  std::vector<PhoneSpan> phones;
  std::string wav;  ///< "" when none was found
};

/// Reads something to render, resampled to `fps` where needed:
///  - an export directory (vertices.npy + faces.npy [+ mask.npy]; or deltas.npy with `rig`;
///    or obj/ | ply/ | frame_*.obj|ply), with phones.TextGrid and speech.wav when present;
///  - a Live Link Face .csv (a corpus take) expanded with `rig` (required for a .csv),
///    with <stem>.TextGrid and <stem>.wav beside it when present.
/// `rig` may be null for export directories that hold vertices.npy or meshes.
/// DataError naming the path when it is none of these.
RenderInput load_render_input(const std::string& path, const BlendshapeRig* rig, double fps = 30);

}  // namespace phonemenet
