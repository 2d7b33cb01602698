#pragma once
/// Helpers shared by the corpus files (datasets/corpus_*.cpp, inspect.cpp): folder listing, corpus.yaml,
/// vertex files, sentence keys. Internal to phonemenet_datasets; the public API is datasets/corpus.h.
#include <torch/types.h>

#include <filesystem>
#include <string>
#include <vector>

#include "datasets/sample.h"

namespace phonemenet::corpus_detail {

bool has_ext(const std::filesystem::path& p, const std::string& ext);
bool is_mesh_file(const std::filesystem::path& p);
/// Sorted regular files (folders = false) or folders of a directory (hidden entries skipped).
std::vector<std::filesystem::path> list_dir(const std::filesystem::path& dir, bool folders);
/// A Live Link Face export folder: the app writes take.json and the take's .mov (or .mp4) beside the CSV.
bool is_take_folder(const std::filesystem::path& dir);
/// Natural order for frame files: by the number in the stem when both have one, else by name.
bool frame_less(const std::filesystem::path& a, const std::filesystem::path& b);

/// The optional ROOT/corpus.yaml (format, fps / source_fps, timecode_fps, subject).
struct CorpusYaml {
  double fps = 0, timecode_fps = 0;
  std::string format, subject;
  std::string file;         ///< "" when there is none
  bool incomplete = false;  ///< `complete: false`: the writer (data synth) did not finish
  int complete_line = 0;    ///< its line
};
CorpusYaml read_corpus_yaml(const std::filesystem::path& root);

/// Vertices [V, 3] of a template / neutral file (.obj/.ply/.off or .npy [V, 3] / [V*3]).
torch::Tensor read_vertices(const std::string& path);
/// Frames [F, V, 3] of a mesh sequence, and the frames that had to be filled in.
struct VertexFrames {
  torch::Tensor frames;
  std::vector<int64_t> missing;    ///< frame numbers absent from a numbered folder (dropped frames)
  std::vector<int64_t> nonfinite;  ///< frames holding a NaN/Inf coordinate (tracking loss)
  int64_t longest_gap = 0;         ///< the longest run of filled frames
};
/// Frames from an .npy ([F, V, 3] or [F, V*3]) or a folder of mesh files numbered by the digits at
/// the end of their stems (frame_00000.ply ...). A number skipped in the sequence's own step (the
/// most common difference: 1, or 2 for frames kept from a halved rate) is a dropped frame; repeated
/// numbers or irregular steps mean the digits are not frame numbers, and the files are taken in name
/// order. Dropped frames and frames with a non-finite coordinate are filled by linear interpolation
/// between the nearest good frames (held at the ends) and listed (`missing`: frame numbers,
/// `nonfinite`: positions). DataError naming the file when no frame is good, or (before any slot is
/// allocated) when more than `max_gap` frames are missing in one place (max_gap < 0: no limit).
VertexFrames read_vertex_frames(const std::string& path, int64_t max_gap = -1);
/// Motion file extensions of a take format (".csv" for arkit, ".json" for beat).
const std::vector<std::string>& motion_exts(const std::string& format);

/// Snaps a time to the frame of the closest phone boundary.
int64_t snap_to_boundary(double t, const std::vector<double>& times, const std::vector<int64_t>& frames);
/// Words joined by single spaces.
std::string join_words(const std::vector<WordSpan>& words);

/// The split key of a sample: its transcript, or "sentence:<name>" without one (vocaset).
std::string sentence_key(const Sample& s);

}  // namespace phonemenet::corpus_detail
