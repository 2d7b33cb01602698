#pragma once
/// The paper's qualitative figures for an experiment's trained runs (`experiment run` draws them
/// from seed 0), rendered with export/render.h (OSMesa + ffmpeg):
///
///   fig7_<utt>.mp4        Figure 7: the ground truth and every method side by side on one test
///                         sentence, with its speech; fig7_<utt>_sheet.png: the contact sheet (a row
///                         per method at the middle of spread-out phones, each tile labelled)
///   fig8_<PHONE>.png      Figure 8: two subjects (rows) × GT and the methods (columns), each tile
///                         at the middle frame of the first <PHONE> (default SH) of the same sentence
///
/// The sentence: the first test sentence (corpus order) that contains the phone and is spoken by at
/// least two subjects; without one, the first test utterance with the phone for Figure 7 and no
/// Figure 8 (a warning says why). Methods predict from the corpus alignment (sample 0, the same
/// protocol as `evaluate`); the meshes are the subject's template plus the predicted deltas on the
/// rig's face vertices.
#include <string>
#include <vector>

#include "phonemenet/config/experiment.h"

namespace phonemenet {

struct ComparisonFigureOptions {
  std::string out;                ///< folder (created)
  std::vector<std::string> runs;  ///< trained run folders (the methods), in column order
  bool phoneme_mean = true;       ///< also the per-phoneme mean baseline
  std::string phone = "SH";       ///< Figure 8's phone (ARPAbet, no stress digit)
  int panel = 256;                ///< panel size in pixels (even)
  bool video = true;              ///< Figure 7's MP4 (false: the contact sheet only)
};

struct ComparisonFigures {
  std::vector<std::string> files;     ///< written
  std::vector<std::string> warnings;  ///< what could not be drawn, and why
  std::string utterance;              ///< Figure 7's test utterance
};

/// Draws the figures (file comment). DataError for missing OSMesa/ffmpeg (naming the package), a run
/// that does not match the corpus, or non-finite predictions (naming the method and utterance).
ComparisonFigures render_comparison_figures(const ExperimentConfig& config,
                                            const ComparisonFigureOptions& options);

}  // namespace phonemenet
