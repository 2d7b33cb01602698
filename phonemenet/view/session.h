#pragma once
/// What `phonemenet view` shows: panels (one animation each) and the timeline they share.
///
/// A PATH given to `view` is one of:
///   - an export folder (`synthesize`/`data export` output: animation.glb, with phones.TextGrid and
///     speech.wav when present): one panel, named after the folder;
///   - a .glb file: one panel, with <stem>.TextGrid / phones.TextGrid and <stem>.wav / speech.wav
///     beside it when present;
///   - a folder of export folders (synthesize with several texts, subjects or samples): one panel each,
///     in name order;
///   - an evaluation folder (`evaluate --out`, or an experiment's seed_S/eval) with view/: one panel per
///     method and GT for the utterance it holds (EvaluateOptions::view_sequences), with that
///     utterance's metrics (MVE, LVE) from results.json.
/// Only files inside the folders given are served: every file a panel shows is resolved once, here
/// (fs::canonical, symlinks followed), and must be a regular file inside its PATH's folder (the .glb's
/// folder for a .glb PATH); view.json names files by relative paths inside view/. A file that
/// resolves elsewhere (`..`, an absolute path, a symlink that leaves the folder) is a DataError naming
/// it, never served.
/// Every .glb is checked before it is served (header, chunks, the morph targets and one weights
/// animation within the BIN chunk): DataError naming the file and what is wrong. Panels whose frame
/// counts or rates differ are kept and the difference is a warning the page shows.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

#include "phonemenet/formats/glb.h"

namespace phonemenet {

struct ViewSpan {
  double start = 0, end = 0;  ///< seconds
  std::string label;
};

struct ViewPanel {
  std::string name, subject, source;  ///< source: the PATH (or folder) it came from
  /// The canonical folder every file below lies in (the PATH's folder; the .glb's for a .glb PATH).
  std::string root;
  // Canonical paths inside `root` (resolved and checked by build_view_session):
  std::string glb;            ///< the animation (.glb) served for it
  std::string weights;        ///< or: a JSON weights track [T][52] on `rig_glb` (evaluation panels)
  std::string rig_glb;        ///< the mesh those weights drive
  std::string wav, textgrid;  ///< "" when absent
  int64_t frames = 0;
  double fps = 0;
  std::vector<ViewSpan> phones, words;
  nlohmann::json metrics;  ///< {MVE, LVE, ...} of its utterance, or null
  bool ground_truth = false;
};

struct ViewSession {
  std::string title;
  std::vector<ViewPanel> panels;
  std::vector<std::string> warnings;
  double fps = 30, duration = 0;
  /// /api/session: panels with their file URLs (files/<k>/glb|wav|weights|rig), the timeline (the first
  /// panel with phones), fps, duration, warnings.
  nlohmann::json to_json() const;
  /// The panel whose phones the timeline shows: the first with any (nullptr when none has).
  const ViewPanel* timeline_panel() const;
  /// The panels' roots, each once, in panel order: the folders whose files the server may send.
  std::vector<std::string> folders() const;
};

/// Reads and checks a .glb written by `export` (or any glTF 2.0 binary with one morph-target mesh and
/// one weights animation): inspect_glb_bytes (formats/glb.h, GlbAnimationInfo) on the file's
/// bytes. DataError naming the path: missing, not a file, and everything inspect_glb_bytes refuses.
GlbAnimationInfo inspect_glb_animation(const std::string& path);

/// The panels of `paths` (see above), checked. DataError naming the path when it is none of these.
ViewSession build_view_session(const std::vector<std::string>& paths);

/// Sets the warnings about panels that do not line up (frame counts, rates, phone timings; recomputed
/// from the panels) and fps and duration. build_view_session calls it; a caller that adds panels calls
/// it again.
void finish_view_session(ViewSession& s);

}  // namespace phonemenet
