// Corpus folders on disk: listing, corpus.yaml, vertex files.
#include "datasets/corpus_files.h"

#include <torch/torch.h>
#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <map>

#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"

namespace phonemenet::corpus_detail {

namespace fs = std::filesystem;

bool has_ext(const fs::path& p, const std::string& ext) {
  return to_lower(p.extension().string()) == ext;
}

bool is_mesh_file(const fs::path& p) {
  return has_ext(p, ".obj") || has_ext(p, ".ply") || has_ext(p, ".off");
}

std::vector<fs::path> list_dir(const fs::path& dir, bool folders) {
  std::vector<fs::path> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name[0] == '.') continue;
    if (folders ? e.is_directory() : e.is_regular_file()) out.push_back(e.path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

bool is_take_folder(const std::filesystem::path& dir) {
  for (const std::filesystem::path& f : list_dir(dir, false)) {
    if (to_lower(f.filename().string()) == "take.json" || has_ext(f, ".mov") || has_ext(f, ".mp4"))
      return true;
  }
  return false;
}

bool frame_less(const fs::path& a, const fs::path& b) {
  auto number = [](const std::string& s) -> long long {
    size_t e = s.find_last_of("0123456789");
    if (e == std::string::npos) return -1;
    size_t b = s.find_last_not_of("0123456789", e);
    b = b == std::string::npos ? 0 : b + 1;
    return std::stoll(s.substr(b, e - b + 1));
  };
  const long long na = number(a.stem().string()), nb = number(b.stem().string());
  if (na >= 0 && nb >= 0 && na != nb) return na < nb;
  return a.filename() < b.filename();
}

CorpusYaml read_corpus_yaml(const fs::path& root) {
  CorpusYaml c;
  const fs::path p = root / "corpus.yaml";
  if (!fs::exists(p)) return c;
  c.file = p.string();
  YAML::Node n;
  try {
    n = YAML::LoadFile(c.file);
  } catch (const YAML::Exception& e) {
    throw FormatError(c.file, e.mark.line + 1, e.msg);
  }
  if (!n.IsMap()) return c;
  auto num = [&](const char* key, double& out) {
    if (!n[key]) return;
    try {
      out = n[key].as<double>();
    } catch (const YAML::Exception&) {
      throw FormatError(c.file, n[key].Mark().line + 1,
                        std::string(key) + ": expected a number, got " + quote(n[key].Scalar()));
    }
    if (!(out > 0 && out <= 1000))
      throw FormatError(c.file, n[key].Mark().line + 1, std::string(key) + ": expected a rate in (0, 1000]");
  };
  num("fps", c.fps);
  if (c.fps == 0) num("source_fps", c.fps);
  num("timecode_fps", c.timecode_fps);
  if (n["format"] && n["format"].IsScalar()) c.format = n["format"].Scalar();
  if (n["subject"] && n["subject"].IsScalar()) c.subject = n["subject"].Scalar();
  if (n["complete"]) {
    bool complete = true;
    try {
      complete = n["complete"].as<bool>();
    } catch (const YAML::Exception&) {
      throw FormatError(c.file, n["complete"].Mark().line + 1,
                        "complete: expected true or false, got " + quote(n["complete"].Scalar()));
    }
    c.incomplete = !complete;
    c.complete_line = n["complete"].Mark().line + 1;
  }
  return c;
}

/// Snaps a time to the frame of the closest phone boundary.
torch::Tensor read_vertices(const std::string& path) {
  if (has_ext(path, ".npy")) {
    torch::Tensor t = read_npy(path).to(torch::kFloat);
    if (t.dim() == 1 && t.size(0) % 3 == 0) t = t.view({-1, 3});
    if (t.dim() != 2 || t.size(1) != 3)
      throw DataError(path + ": expected a template of shape [V, 3] or [V*3], got " +
                      quote(c10::str(t.sizes())));
    return t.contiguous();
  }
  return read_mesh(path).vertices.to(torch::kFloat);
}

/// The number at the end of a frame file's stem (-1 when it has none).
long long frame_number(const fs::path& f) {
  const std::string s = f.stem().string();
  const size_t e = s.find_last_of("0123456789");
  if (e == std::string::npos || e + 1 != s.size()) return -1;
  size_t b = s.find_last_not_of("0123456789", e);
  b = b == std::string::npos ? 0 : b + 1;
  if (e - b > 15) return -1;
  return std::stoll(s.substr(b, e - b + 1));
}

/// Fills the frames flagged bad [F] by linear interpolation between the nearest good ones.
void fill_bad_frames(torch::Tensor& frames, const std::vector<bool>& bad, const std::string& path,
                     int64_t& longest) {
  const auto F = static_cast<int64_t>(bad.size());
  int64_t prev = -1;
  longest = 0;
  for (int64_t t = 0; t <= F; ++t) {
    if (t < F && bad[static_cast<size_t>(t)]) continue;
    const int64_t gap = t - prev - 1;  // bad frames strictly between prev and t
    if (gap > 0) {
      longest = std::max(longest, gap);
      if (prev < 0 && t >= F) throw DataError(path + ": no frame of the sequence holds finite vertices");
      for (int64_t u = prev + 1; u < t; ++u) {
        if (prev < 0)
          frames[u].copy_(frames[t]);
        else if (t >= F)
          frames[u].copy_(frames[prev]);
        else
          frames[u].copy_(torch::lerp(frames[prev], frames[t],
                                      static_cast<double>(u - prev) / static_cast<double>(t - prev)));
      }
    }
    prev = t;
  }
}

VertexFrames read_vertex_frames(const std::string& path, int64_t max_gap) {
  VertexFrames out;
  torch::Tensor t;
  std::vector<bool> bad;
  if (fs::is_directory(path)) {
    std::vector<fs::path> files;
    for (const auto& f : list_dir(path, false))
      if (is_mesh_file(f)) files.push_back(f);
    std::sort(files.begin(), files.end(), frame_less);
    if (files.empty()) throw DataError(path + ": no .obj/.ply frames in the folder");
    // Numbered frames: a number skipped in the sequence's own step (1 for 0,1,2,...; 2 for
    // 1,3,5,... kept from a halved rate) is a dropped frame, kept as a slot to fill. Repeated
    // numbers or steps that do not divide every difference mean the digits are not frame numbers:
    // the files are then taken in name order, as they are.
    std::vector<long long> numbers;
    bool numbered = files.size() >= 2;
    for (const auto& f : files) {
      numbers.push_back(frame_number(f));
      numbered = numbered && numbers.back() >= 0;
    }
    long long step = 0;
    if (numbered) {
      std::map<long long, size_t> diffs;
      for (size_t i = 1; i < numbers.size(); ++i) ++diffs[numbers[i] - numbers[i - 1]];
      size_t best = 0;
      for (const auto& [d, n] : diffs)
        if (n > best) best = n, step = d;
      numbered = step > 0;
      for (const auto& [d, n] : diffs) numbered = numbered && d > 0 && d % step == 0;
    }
    std::vector<torch::Tensor> frames;
    frames.reserve(files.size());
    for (size_t i = 0; i < files.size(); ++i) {
      if (numbered && i > 0) {
        const long long gap = (numbers[i] - numbers[i - 1]) / step - 1;
        if (max_gap >= 0 && gap > max_gap)
          throw DataError(files[i].string() + ": " + std::to_string(gap) +
                          " frame(s) missing before it (after " + files[i - 1].filename().string() +
                          "), more than data.max_gap_frames = " + std::to_string(max_gap) +
                          ", too long to interpolate");
        for (long long m = 1; m <= gap; ++m) {
          out.missing.push_back(numbers[i - 1] + m * step);
          frames.push_back(torch::Tensor());
          bad.push_back(true);
        }
      }
      torch::Tensor v = read_mesh(files[i].string()).vertices.to(torch::kFloat);
      if (!frames.empty() && frames[0].defined() && v.size(0) != frames[0].size(0))
        throw DataError(files[i].string() + ": frame has " + std::to_string(v.size(0)) +
                        " vertices, the first frame " + std::to_string(frames[0].size(0)));
      frames.push_back(v);
      bad.push_back(false);
    }
    for (auto& f : frames)
      if (!f.defined()) f = torch::zeros_like(frames[0]);
    t = torch::stack(frames);
  } else {
    t = read_npy(path).to(torch::kFloat);
    if (t.dim() == 2 && t.size(1) % 3 == 0) t = t.view({t.size(0), -1, 3});
    if (t.dim() != 3 || t.size(2) != 3)
      throw DataError(path + ": expected vertices of shape [F, V, 3] or [F, V*3], got " +
                      quote(c10::str(t.sizes())));
    t = t.contiguous();
    bad.assign(static_cast<size_t>(t.size(0)), false);
  }
  // Tracking loss: frames with a non-finite coordinate.
  const torch::Tensor finite = torch::isfinite(t).flatten(1).all(1).contiguous();
  const bool* fp = finite.data_ptr<bool>();
  for (int64_t i = 0; i < t.size(0); ++i)
    if (!fp[i] && !bad[static_cast<size_t>(i)]) {
      bad[static_cast<size_t>(i)] = true;
      out.nonfinite.push_back(i);
    }
  if (!out.missing.empty() || !out.nonfinite.empty()) fill_bad_frames(t, bad, path, out.longest_gap);
  out.frames = t;
  return out;
}

const std::vector<std::string>& motion_exts(const std::string& format) {
  static const std::vector<std::string> csv{".csv"}, json{".json"};
  return format == "beat" ? json : csv;
}

}  // namespace phonemenet::corpus_detail
