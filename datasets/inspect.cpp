// `data inspect`: files by type, rigs, corpora (datasets/inspect.h).
#include "datasets/inspect.h"

#include <torch/torch.h>

#include <filesystem>
#include <set>

#include "datasets/corpus.h"
#include "datasets/corpus_files.h"
#include "datasets/rig.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/beat_json.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/safetensors.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/formats/wav.h"

namespace phonemenet {

namespace inspect_detail {

namespace fs = std::filesystem;

std::string dtype_name(const torch::Tensor& t) {
  switch (t.scalar_type()) {
    case torch::kFloat32:
      return "float32";
    case torch::kFloat64:
      return "float64";
    case torch::kFloat16:
      return "float16";
    case torch::kBFloat16:
      return "bfloat16";
    case torch::kInt8:
      return "int8";
    case torch::kInt16:
      return "int16";
    case torch::kInt32:
      return "int32";
    case torch::kInt64:
      return "int64";
    case torch::kUInt8:
      return "uint8";
    case torch::kBool:
      return "bool";
    default:
      return c10::toString(t.scalar_type());
  }
}

nlohmann::json shape_names(const std::vector<bool>& present, bool want) {
  nlohmann::json out = nlohmann::json::array();
  for (int i = 0; i < kArkitCount; ++i)
    if (present[i] == want) out.push_back(arkit_names()[i]);
  return out;
}

nlohmann::json take_json(const std::string& path, const std::string& kind, const torch::Tensor& weights,
                         const std::vector<bool>& present, double fps, const std::vector<double>& times) {
  const int64_t frames = weights.size(0);
  nlohmann::json j = {
      {"path", path},
      {"kind", kind},
      {"frames", frames},
      {"fps", fps},
      {"seconds", times.empty() ? 0.0 : times.back() - times.front() + (fps > 0 ? 1.0 / fps : 0.0)},
      {"shapes_found", shape_names(present, true)},
      {"shapes_missing", shape_names(present, false)}};
  return j;
}

nlohmann::json rig_json(const std::string& path, const BlendshapeRig& rig) {
  nlohmann::json disp = nlohmann::json::object();
  const torch::Tensor md = rig.max_displacement();
  for (int i = 0; i < kArkitCount; ++i)
    if (rig.present()[i]) disp[arkit_names()[i]] = static_cast<double>(md[i].item<float>());
  nlohmann::json regions = nlohmann::json::object();
  for (const auto& [name, list] : rig.regions()) {
    regions[name] = {{"vertices", list.size()}, {"masked", rig.masked_region(name).numel()}};
  }
  return {{"path", path},
          {"kind", "rig"},
          {"name", rig.name()},
          {"vertices", rig.num_vertices()},
          {"masked_vertices", rig.num_masked_vertices()},
          {"faces", rig.faces().size(0)},
          {"shapes_present", shape_names(rig.present(), true)},
          {"shapes_absent", shape_names(rig.present(), false)},
          {"max_displacement", disp},
          {"regions", regions}};
}

nlohmann::json mesh_json(const std::string& path, const Mesh& m) {
  const torch::Tensor& f = m.faces;
  nlohmann::json sizes = nlohmann::json::object();
  if (f.size(0) > 0) {
    const torch::Tensor per_face = (f >= 0).sum(1);
    const torch::Tensor counts = torch::bincount(per_face);
    for (int64_t k = 0; k < counts.size(0); ++k)
      if (counts[k].item<int64_t>() > 0) sizes[std::to_string(k)] = counts[k].item<int64_t>();
  }
  const torch::Tensor lo = std::get<0>(m.vertices.min(0)), hi = std::get<0>(m.vertices.max(0));
  auto vec3 = [](const torch::Tensor& t) {
    return nlohmann::json::array({t[0].item<double>(), t[1].item<double>(), t[2].item<double>()});
  };
  return {{"path", path},         {"kind", "mesh"},         {"vertices", m.vertices.size(0)},
          {"faces", f.size(0)},   {"face_size", f.size(1)}, {"face_sizes", sizes},
          {"bbox_min", vec3(lo)}, {"bbox_max", vec3(hi)}};
}

nlohmann::json tensor_json(const torch::Tensor& t) {
  return {{"shape", t.sizes().vec()}, {"dtype", dtype_name(t)}};
}

bool is_rig_dir(const fs::path& p) {
  return fs::exists(p / "generic_neutral_mesh.obj") || fs::exists(p / "rig.yaml") ||
         fs::exists(p / "rig.yml");
}

nlohmann::json inspect_path_impl(const std::string& path, const InspectOptions& options) {
  if (path == "procedural") return rig_json(path, BlendshapeRig::procedural());
  std::error_code ec;
  const fs::path p(path);
  if (fs::is_directory(p, ec)) {
    if (is_rig_dir(p)) return rig_json(path, BlendshapeRig::load(path));
    nlohmann::json j = inspect_corpus_json(path, options);
    if (!j.contains("path")) j["path"] = path;
    if (!j.contains("kind")) j["kind"] = "corpus";
    return j;
  }
  if (!fs::exists(p, ec)) throw DataError(path + ": no such file or directory");
  const std::string ext = to_lower(p.extension().string());
  if (ext == ".csv") {
    LlfReadOptions o;
    o.strict = options.strict;
    o.timecode_fps = options.timecode_fps;
    const LlfTake t = read_llf_csv(path, o);
    nlohmann::json j = take_json(path, "llf_csv", t.weights, t.present, t.fps, t.times);
    j["timecode_fps"] = t.timecode_fps;
    j["rotations"] = t.rotations.defined();
    j["strict"] = options.strict;
    nlohmann::json segments = nlohmann::json::array();
    for (const auto& [b, e] : t.segments) segments.push_back({b, e});
    j["segments"] = segments;
    j["repairs"] = llf_repairs_json(t.repairs, t.fps);
    return j;
  }
  if (ext == ".json") {
    const BeatTake t = read_beat_json(path);
    return take_json(path, "beat_json", t.weights, t.present, t.fps, t.times);
  }
  if (ext == ".textgrid") {
    const TextGrid tg = read_textgrid(path);
    nlohmann::json tiers = nlohmann::json::array();
    for (const auto& tier : tg.tiers) {
      nlohmann::json tj = {{"name", tier.name},
                           {"kind", tier.is_interval ? "interval" : "point"},
                           {"xmin", tier.xmin},
                           {"xmax", tier.xmax}};
      if (tier.is_interval)
        tj["intervals"] = tier.intervals.size();
      else
        tj["points"] = tier.points.size();
      tiers.push_back(tj);
    }
    return {{"path", path}, {"kind", "textgrid"}, {"xmin", tg.xmin}, {"xmax", tg.xmax}, {"tiers", tiers}};
  }
  if (ext == ".obj" || ext == ".ply" || ext == ".off") return mesh_json(path, read_mesh(path));
  if (ext == ".npy") {
    nlohmann::json j = tensor_json(read_npy(path));
    j["path"] = path;
    j["kind"] = "npy";
    return j;
  }
  if (ext == ".safetensors") {
    const SafetensorsFile f = read_safetensors(path);
    nlohmann::json tensors = nlohmann::json::array();
    for (const auto& [name, t] : f.tensors) {
      nlohmann::json tj = tensor_json(t);
      tj["name"] = name;
      tensors.push_back(tj);
    }
    return {{"path", path}, {"kind", "safetensors"}, {"tensors", tensors}, {"metadata", f.metadata}};
  }
  if (ext == ".wav") {
    const Audio a = read_wav(path);
    return {{"path", path},
            {"kind", "wav"},
            {"sample_rate", a.sample_rate},
            {"channels", a.samples.size(0)},
            {"samples", a.samples.size(1)},
            {"seconds", a.sample_rate > 0 ? static_cast<double>(a.samples.size(1)) / a.sample_rate : 0.0}};
  }
  if (ext == ".yaml" || ext == ".yml") return rig_json(path, BlendshapeRig::from_manifest(path));
  throw DataError(path + ": cannot inspect files of type " +
                  quote(ext.empty() ? p.filename().string() : ext) +
                  " (known: .csv .json .TextGrid .obj .ply .off .npy .safetensors .wav, rig .yaml, folders)");
}

}  // namespace inspect_detail

nlohmann::json inspect_path(const std::string& path, const InspectOptions& options) {
  return inspect_detail::inspect_path_impl(path, options);
}

nlohmann::json inspect_corpus_json(const std::string& dir, const InspectOptions& options) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(dir)) throw DataError(quote(dir) + " is not a corpus directory");
  const corpus_detail::CorpusYaml yaml = corpus_detail::read_corpus_yaml(dir);
  DataConfig data;
  data.root = dir;
  data.strict = options.strict;
  // One Live Link Face take folder: its parent indexed, only this take reported; with a transcript
  // and audio it is usable (aligned, as data.alignments: auto would).
  const bool one_take = corpus_detail::is_take_folder(dir);
  if (one_take) data.alignments = "auto";
  const std::string take_dir = fs::absolute(dir).lexically_normal().string();
  if (one_take) data.root = fs::absolute(dir).lexically_normal().parent_path().string();
  static const std::set<std::string> known{"arkit", "beat", "meshes", "vocaset"};
  if (one_take) {
    data.format = "arkit";
  } else if (known.count(yaml.format)) {
    data.format = yaml.format;
  } else if (fs::is_directory(fs::path(dir) / "vertices_npy")) {
    data.format = "vocaset";
  } else if (fs::exists(fs::path(dir) / "neutral.obj") || fs::exists(fs::path(dir) / "neutral.ply") ||
             fs::exists(fs::path(dir) / "neutral.npy")) {
    data.format = "meshes";
  } else {
    const fs::path sdir =
        fs::is_directory(fs::path(dir) / "subjects") ? fs::path(dir) / "subjects" : fs::path(dir);
    int64_t csv = 0, json = 0;
    for (const auto& d : corpus_detail::list_dir(sdir, true)) {
      std::vector<fs::path> folders = {d};  // a subject folder, its take folders, or a take folder
      for (const auto& t : corpus_detail::list_dir(d, true))
        if (corpus_detail::is_take_folder(t)) folders.push_back(t);
      for (const auto& folder : folders)
        for (const auto& f : corpus_detail::list_dir(folder, false)) {
          csv += corpus_detail::has_ext(f, ".csv");
          json += corpus_detail::has_ext(f, ".json") && f.filename() != "take.json";
        }
    }
    if (csv == 0 && json == 0)
      throw DataError(quote(dir) + ": no corpus layout recognised (see datasets/README.md)");
    data.format = json > csv ? "beat" : "arkit";
  }
  CorpusIndex idx = index_corpus(data);
  if (one_take) {
    auto inside = [&](const std::string& f) {
      const std::string a = fs::absolute(f).lexically_normal().string();
      return a == take_dir || a.rfind(take_dir + "/", 0) == 0;
    };
    std::vector<UtteranceFiles> u;
    for (const auto& x : idx.utterances)
      if (inside(x.motion)) u.push_back(x);
    idx.utterances = u;
    std::vector<CorpusProblem> problems, skipped;
    for (const auto& p : idx.problems)
      if (inside(p.file)) problems.push_back(p);
    for (const auto& p : idx.skipped)
      if (inside(p.file)) skipped.push_back(p);
    idx.problems = problems;
    idx.skipped = skipped;
  }
  nlohmann::json j;
  j["path"] = dir;
  j["kind"] = one_take ? "take folder" : "corpus";
  j["format"] = data.format;
  nlohmann::json subjects = nlohmann::json::object();
  for (const auto& u : idx.utterances) subjects[u.subject] = subjects.value(u.subject, 0) + 1;
  j["subjects"] = subjects;
  j["utterances"] = idx.utterances.size();
  j["source_files"] = idx.source_files.size();
  if (idx.source_fps > 0) j["source_fps"] = idx.source_fps;
  nlohmann::json problems = nlohmann::json::array();
  for (const auto& p : idx.problems) problems.push_back({{"file", p.file}, {"reason", p.reason}});
  // Frames at the model rate (30 fps), per subject: every utterance is loaded (motion + alignment);
  // one that fails to load is listed under problems instead of stopping the inspection.
  int64_t frames = 0;
  nlohmann::json subject_frames = nlohmann::json::object();
  std::vector<nlohmann::json> repairs;
  for (const auto& u : idx.utterances) {
    try {
      const LoadedUtterance lu = load_utterance(idx, u, data);
      for (const Sample& s : lu.parts) {
        frames += s.num_frames();
        subject_frames[u.subject] = subject_frames.value(u.subject, int64_t{0}) + s.num_frames();
      }
      if (!lu.repairs.is_null()) repairs.push_back(lu.repairs);
    } catch (const std::exception& e) {
      problems.push_back({{"file", u.motion}, {"reason", e.what()}});
    }
  }
  j["repairs"] = repairs_summary_json(repairs);
  j["fps"] = data.fps;
  j["frames"] = frames;
  j["subject_frames"] = subject_frames;
  j["problems"] = problems;
  nlohmann::json skipped = nlohmann::json::array();
  for (const auto& p : idx.skipped) skipped.push_back({{"file", p.file}, {"reason", p.reason}});
  j["skipped"] = skipped;
  if (one_take && !idx.utterances.empty()) {
    const UtteranceFiles& t = idx.utterances.front();
    j["files"] = {
        {"csv", t.motion}, {"textgrid", t.textgrid}, {"transcript", t.transcript}, {"audio", t.audio}};
  }
  return j;
}

}  // namespace phonemenet
