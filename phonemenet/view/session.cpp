// The panels `phonemenet view` shows (see session.h).
#include "phonemenet/view/session.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/formats/textgrid.h"

namespace phonemenet {

namespace fs = std::filesystem;

namespace view_session_detail {

int64_t component_bytes(int64_t type) {
  switch (type) {
    case 5120:
    case 5121:
      return 1;
    case 5122:
    case 5123:
      return 2;
    case 5125:
    case 5126:
      return 4;
    default:
      return 0;
  }
}

int64_t components(const std::string& type) {
  static const std::map<std::string, int64_t> n = {{"SCALAR", 1}, {"VEC2", 2}, {"VEC3", 3}, {"VEC4", 4},
                                                   {"MAT2", 4},   {"MAT3", 9}, {"MAT4", 16}};
  const auto it = n.find(type);
  return it == n.end() ? 0 : it->second;
}

std::vector<ViewSpan> tier_spans(const TextGrid& tg, const std::string& kind) {
  std::vector<ViewSpan> out;
  const TextGridTier* t = tg.find_tier(kind);
  if (!t) return out;
  for (const auto& iv : t->intervals) out.push_back({iv.xmin, iv.xmax, iv.text});
  return out;
}

/// The first existing file of `names` in `dir` ("" when none).
std::string first_existing(const fs::path& dir, const std::vector<std::string>& names) {
  for (const auto& n : names)
    if (fs::is_regular_file(dir / n)) return (dir / n).string();
  return "";
}

ViewPanel glb_panel(const fs::path& glb, const std::string& name, const std::string& source) {
  ViewPanel p;
  p.name = name;
  p.source = source;
  p.glb = fs::absolute(glb).lexically_normal().string();
  const GlbAnimationInfo info = inspect_glb_animation(p.glb);
  p.frames = info.frames;
  p.fps = info.fps;
  const fs::path dir = fs::path(p.glb).parent_path();
  const std::string stem = glb.stem().string();
  p.textgrid = first_existing(dir, {stem + ".TextGrid", "phones.TextGrid"});
  p.wav = first_existing(dir, {stem + ".wav", "speech.wav"});
  if (!p.textgrid.empty()) {
    const TextGrid tg = read_textgrid(p.textgrid);
    p.phones = tier_spans(tg, "phones");
    p.words = tier_spans(tg, "words");
  }
  return p;
}

std::string folder_name(const fs::path& p) {
  fs::path q = fs::absolute(p).lexically_normal();
  if (q.filename().empty()) q = q.parent_path();
  return q.filename().string();
}

/// An evaluation folder's view/: panels per method (weights on the shared rig .glb) and GT.
bool add_evaluation_panels(const fs::path& dir, ViewSession& s) {
  const fs::path view = dir / "view";
  if (!fs::is_regular_file(view / "view.json")) return false;
  const std::string vj = (view / "view.json").string();
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_file_bytes(vj));
  } catch (const nlohmann::json::exception& e) {
    throw DataError(vj + ": not valid JSON (" + e.what() + ")");
  }
  const std::string rig = (view / j.value("rig", std::string("rig.glb"))).string();
  inspect_glb_animation(rig);  // checked before it is served
  const fs::path tg = view / "phones.TextGrid";
  std::vector<ViewSpan> phones, words;
  if (fs::is_regular_file(tg)) {
    const TextGrid g = read_textgrid(tg.string());
    phones = tier_spans(g, "phones");
    words = tier_spans(g, "words");
  }
  const std::string wav = fs::is_regular_file(view / "speech.wav") ? (view / "speech.wav").string() : "";
  if (!j.contains("panels") || !j["panels"].is_array() || j["panels"].empty())
    throw DataError(vj + ": no panels");
  for (const auto& pj : j["panels"]) {
    ViewPanel p;
    p.name = pj.value("name", std::string());
    p.source = dir.string();
    p.subject = pj.value("subject", std::string());
    p.weights = (view / pj.value("weights", std::string())).string();
    if (!fs::is_regular_file(p.weights))
      throw DataError(vj + ": panel " + quote(p.name) + ": missing " + p.weights);
    p.rig_glb = rig;
    p.frames = pj.value("frames", int64_t{0});
    p.fps = j.value("fps", 0.0);
    p.metrics = pj.contains("metrics") ? pj["metrics"] : nlohmann::json();
    p.ground_truth = pj.value("ground_truth", false);
    p.textgrid = fs::is_regular_file(tg) ? tg.string() : "";
    p.phones = phones;
    p.words = words;
    p.wav = wav;
    s.panels.push_back(std::move(p));
  }
  s.title = j.value("title", folder_name(dir));
  return true;
}

}  // namespace view_session_detail

GlbAnimationInfo inspect_glb_animation(const std::string& path) {
  using namespace view_session_detail;
  if (!fs::exists(path)) throw DataError(path + ": file not found");
  if (!fs::is_regular_file(path)) throw DataError(path + ": not a file");
  GlbChunks c;
  try {
    c = parse_glb(read_file_bytes(path), path);
  } catch (const FormatError& e) {
    throw DataError(std::string(e.what()) + " (not a complete .glb: re-export it)");
  }
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(c.json);
  } catch (const nlohmann::json::exception& e) {
    throw DataError(path + ": the JSON chunk is not valid JSON (" + e.what() + ")");
  }
  auto fail = [&](const std::string& what) { throw DataError(path + ": " + what); };
  const auto& views = j.value("bufferViews", nlohmann::json::array());
  const auto& accessors = j.value("accessors", nlohmann::json::array());
  for (size_t k = 0; k < views.size(); ++k) {
    const int64_t off = views[k].value("byteOffset", int64_t{0}),
                  len = views[k].value("byteLength", int64_t{0});
    if (off < 0 || len < 0 || off + len > static_cast<int64_t>(c.bin.size()))
      fail("bufferView " + std::to_string(k) + " (bytes " + std::to_string(off) + ".." +
           std::to_string(off + len) + ") runs past the BIN chunk (" + std::to_string(c.bin.size()) +
           " bytes): the file is cut or corrupt");
  }
  for (size_t k = 0; k < accessors.size(); ++k) {
    const auto& a = accessors[k];
    if (!a.contains("bufferView")) continue;
    const int64_t v = a["bufferView"].get<int64_t>();
    if (v < 0 || v >= static_cast<int64_t>(views.size()))
      fail("accessor " + std::to_string(k) + ": no bufferView " + std::to_string(v));
    const int64_t bytes =
        a.value("byteOffset", int64_t{0}) + a.value("count", int64_t{0}) *
                                                component_bytes(a.value("componentType", int64_t{0})) *
                                                components(a.value("type", std::string()));
    if (bytes > views[static_cast<size_t>(v)].value("byteLength", int64_t{0}))
      fail("accessor " + std::to_string(k) + " needs " + std::to_string(bytes) +
           " bytes, its bufferView has " +
           std::to_string(views[static_cast<size_t>(v)].value("byteLength", int64_t{0})));
  }
  GlbAnimationInfo info;
  for (const auto& m : j.value("meshes", nlohmann::json::array()))
    for (const auto& prim : m.value("primitives", nlohmann::json::array()))
      info.targets = std::max<int64_t>(
          info.targets, static_cast<int64_t>(prim.value("targets", nlohmann::json::array()).size()));
  if (info.targets == 0) fail("no mesh with morph targets (the viewer animates morph-target weights)");
  for (const auto& an : j.value("animations", nlohmann::json::array())) {
    for (const auto& ch : an.value("channels", nlohmann::json::array())) {
      if (ch.value("/target/path"_json_pointer, std::string()) != "weights") continue;
      const int64_t si = ch.value("sampler", int64_t{-1});
      const auto& samplers = an.value("samplers", nlohmann::json::array());
      if (si < 0 || si >= static_cast<int64_t>(samplers.size()))
        fail("an animation channel names no sampler");
      const int64_t in = samplers[static_cast<size_t>(si)].value("input", int64_t{-1});
      if (in < 0 || in >= static_cast<int64_t>(accessors.size()))
        fail("an animation sampler names no input accessor");
      const auto& acc = accessors[static_cast<size_t>(in)];
      info.frames = acc.value("count", int64_t{0});
      double last = 0;
      if (acc.contains("max") && acc["max"].is_array() && !acc["max"].empty())
        last = acc["max"][0].get<double>();
      // The times are float32 (t / fps): the rate to a thousandth (29.97 stays 29.97).
      if (info.frames > 1 && last > 0)
        info.fps = std::round(1000.0 * static_cast<double>(info.frames - 1) / last) / 1000.0;
      if (info.frames < 1) fail("the weights animation has no keyframes");
      return info;
    }
  }
  fail("no animation of the morph-target weights");
  return info;
}

ViewSession build_view_session(const std::vector<std::string>& paths) {
  using namespace view_session_detail;
  ViewSession s;
  if (paths.empty())
    throw DataError("view: give at least one PATH (an export folder, a .glb, an evaluation folder)");
  for (const std::string& path : paths) {
    const fs::path p(path);
    if (!fs::exists(p)) throw DataError(path + ": not found");
    if (fs::is_regular_file(p)) {
      if (p.extension() != ".glb")
        throw DataError(path + ": not a .glb (give a .glb, an export folder or an evaluation folder)");
      const std::string parent = folder_name(fs::absolute(p).parent_path());
      s.panels.push_back(glb_panel(p, p.stem() == "animation" ? parent : p.stem().string(), path));
      continue;
    }
    if (fs::is_regular_file(p / "animation.glb")) {
      s.panels.push_back(glb_panel(p / "animation.glb", folder_name(p), path));
      continue;
    }
    if (add_evaluation_panels(p, s)) continue;
    std::vector<fs::path> subs;
    for (const auto& e : fs::directory_iterator(p))
      if (e.is_directory() && fs::is_regular_file(e.path() / "animation.glb")) subs.push_back(e.path());
    std::sort(subs.begin(), subs.end());
    if (subs.empty()) {
      const bool evaluation = fs::is_regular_file(p / "results.json");
      throw DataError(
          path + (evaluation ? ": an evaluation folder without view/ (written by evaluate since the viewer "
                               "came: evaluate it again)"
                             : ": no animation.glb here or in its subfolders (export with --formats glb)"));
    }
    for (const auto& sub : subs) s.panels.push_back(glb_panel(sub / "animation.glb", folder_name(sub), path));
  }
  // Panels named alike (two runs' S01): the PATH tells them apart.
  std::map<std::string, int> count;
  for (const auto& p : s.panels) ++count[p.name];
  for (auto& p : s.panels)
    if (count[p.name] > 1 && !p.source.empty()) p.name = folder_name(p.source) + "/" + p.name;
  if (s.title.empty()) {
    std::vector<std::string> names;
    for (const auto& p : paths) names.push_back(folder_name(p));
    s.title = names.size() == 1 ? names[0] : std::to_string(s.panels.size()) + " panels";
  }
  finish_view_session(s);
  return s;
}

void finish_view_session(ViewSession& s) {
  s.warnings.clear();  // every warning is derived from the panels: recomputed
  if (s.panels.empty()) return;
  s.fps = 0;
  for (const auto& p : s.panels)
    if (p.fps > 0) {
      s.fps = p.fps;
      break;
    }
  if (!(s.fps > 0)) s.fps = 30;
  s.duration = 0;
  std::set<int64_t> frames;
  std::set<long long> rates;
  for (const auto& p : s.panels) {
    const double fps = p.fps > 0 ? p.fps : s.fps;
    s.duration = std::max(s.duration, static_cast<double>(p.frames) / fps);  // frame k shows [k, k+1) / fps
    frames.insert(p.frames);
    rates.insert(std::llround(fps * 1000));
  }
  if (frames.size() > 1) {
    std::string w = "frames differ between panels:";
    for (const auto& p : s.panels) w += " " + p.name + " " + std::to_string(p.frames) + ",";
    w.back() = ';';
    s.warnings.push_back(w + " a shorter panel holds its last frame");
  }
  if (rates.size() > 1) {
    std::string w = "frame rates differ between panels:";
    for (const auto& p : s.panels) w += " " + p.name + " " + std::to_string(p.fps) + ",";
    w.back() = ';';
    s.warnings.push_back(w + " each plays at its own rate; frame steps use " + std::to_string(s.fps));
  }
  const ViewPanel* timing = s.timeline_panel();
  if (timing)
    for (const auto& p : s.panels) {
      if (p.phones.empty() || &p == timing) continue;
      bool same = p.phones.size() == timing->phones.size();
      for (size_t k = 0; same && k < p.phones.size(); ++k)
        same = p.phones[k].label == timing->phones[k].label &&
               std::abs(p.phones[k].start - timing->phones[k].start) < 1e-3;
      if (!same)
        s.warnings.push_back("phone timings differ: the timeline shows " + timing->name + "'s; " + p.name +
                             " has other phones or times");
    }
}

const ViewPanel* ViewSession::timeline_panel() const {
  for (const auto& p : panels)
    if (!p.phones.empty()) return &p;
  return nullptr;
}

nlohmann::json ViewSession::to_json() const {
  nlohmann::json panels = nlohmann::json::array();
  auto spans = [](const std::vector<ViewSpan>& v) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& x : v) a.push_back({{"start", x.start}, {"end", x.end}, {"label", x.label}});
    return a;
  };
  for (size_t k = 0; k < this->panels.size(); ++k) {
    const ViewPanel& p = this->panels[k];
    const std::string base = "files/" + std::to_string(k) + "/";
    nlohmann::json j = {{"name", p.name},
                        {"subject", p.subject},
                        {"source", p.source},
                        {"frames", p.frames},
                        {"fps", p.fps > 0 ? p.fps : fps},
                        {"ground_truth", p.ground_truth},
                        {"metrics", p.metrics},
                        {"glb", p.glb.empty() ? nlohmann::json() : nlohmann::json(base + "glb")},
                        {"weights", p.weights.empty() ? nlohmann::json() : nlohmann::json(base + "weights")},
                        {"rig", p.rig_glb.empty() ? nlohmann::json() : nlohmann::json(base + "rig")},
                        {"wav", p.wav.empty() ? nlohmann::json() : nlohmann::json(base + "wav")},
                        {"phones", spans(p.phones)},
                        {"words", spans(p.words)}};
    panels.push_back(j);
  }
  nlohmann::json timeline = {{"phones", nlohmann::json::array()}, {"words", nlohmann::json::array()}};
  if (const ViewPanel* p = timeline_panel())
    timeline = {{"phones", spans(p->phones)}, {"words", spans(p->words)}, {"from", p->name}};
  return {{"title", title},       {"fps", fps},       {"duration", duration},
          {"warnings", warnings}, {"panels", panels}, {"timeline", timeline}};
}

}  // namespace phonemenet
