#pragma once
/// `phonemenet data inspect PATH...`: what a file, rig or corpus contains, as one JSON object.
///   .csv (Live Link Face take)  frames, fps, seconds, shapes found / missing, rotations, segments and
///                               the repairs the reader made (clamped per shape, gaps with positions
///                               and lengths, rows removed); with strict, the reader's refusal instead
///   .json (BEAT take)           frames, fps, shapes found / missing
///   .TextGrid                   tiers: name, kind, interval / point counts
///   .obj .ply .off (mesh)       vertices, faces, face size
///   .npy                        shape, dtype;  .safetensors: tensors with shapes and dtypes
///   .wav                        sample rate, channels, samples, seconds
///   `procedural`, an ICT-FaceKit folder, a folder with rig.yaml, a rig manifest .yaml
///                               vertices, masked vertices, shapes present / absent, per-shape max
///                               displacement, regions with sizes
///   a Live Link Face take folder (take.json / .mov beside the CSV)
///                               kind "take folder": the files chosen (CSV, TextGrid, transcript,
///                               audio), frames (aligned from the audio when there is no TextGrid),
///                               problems, and why it would be skipped
///   any other folder            a corpus (inspect_corpus_json): subjects, utterances, frames,
///                               problems, skipped take folders
#include <nlohmann/json.hpp>

#include <string>

namespace phonemenet {

struct InspectOptions {
  bool strict = false;       ///< read captures without repairs (today's refusal)
  double timecode_fps = 60;  ///< LLF timecode rate for single .csv files
};

/// One JSON object describing `path`. Throws DataError/FormatError naming the path for unknown
/// types, missing files and bad content.
nlohmann::json inspect_path(const std::string& path, const InspectOptions& options = {});

/// A corpus folder: format (corpus.yaml `format` or detected from the layout), subjects, utterance
/// counts per subject, problems (missing partners, utterances that fail to load), frames at 30 fps
/// per subject, and the summed capture repairs. Throws DataError when `dir` is no corpus.
nlohmann::json inspect_corpus_json(const std::string& dir, const InspectOptions& options = {});

}  // namespace phonemenet
