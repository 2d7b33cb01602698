#pragma once
/// BEAT dataset facial JSON: `{"names": [...] (optional), "frames": [{"weights": [...], "time": t}, ...]}`.
///
/// Without "names", the weights follow arkit_beat_order() (the 51 alphabetical camelCase names, no
/// tongueOut) when a frame has 51 values, or arkit_alphabetical_order() (with tongueOut) when it has 52.
/// With "names", each name is matched by arkit_index() and every frame must have that many weights.
/// BEAT is captured at 60 fps.
#include <torch/types.h>

#include <string>
#include <vector>

namespace phonemenet {

struct BeatTake {
  torch::Tensor weights;      ///< [T, 52] float32 in [0, 1], canonical order (arkit_names()), 0 where absent
  std::vector<bool> present;  ///< 52 flags in canonical order
  std::vector<double> times;  ///< T timestamps in seconds: each frame's "time" when given, else t / fps
  double fps = 60;            ///< the sample rate passed in
};

/// Parses BEAT JSON held in `bytes`; `name` is used in error messages.
/// Throws FormatError naming the frame index and value on: invalid JSON, missing/ill-typed "frames",
/// a frame whose weight count differs from 51/52 (or from "names"), non-numeric or non-finite
/// weights, weights outside [0, 1] by more than 1e-3, unknown or duplicate names, and non-increasing
/// "time" values.
BeatTake parse_beat_json(const std::string& bytes, const std::string& name, double fps = 60);
/// Reads the file at `path` and calls parse_beat_json().
BeatTake read_beat_json(const std::string& path, double fps = 60);

}  // namespace phonemenet
