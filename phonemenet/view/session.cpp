// The panels `phonemenet view` shows (see session.h).
#include "phonemenet/view/session.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <system_error>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/formats/textgrid.h"

namespace phonemenet {

namespace fs = std::filesystem;

namespace view_session_detail {

std::vector<ViewSpan> tier_spans(const TextGrid& tg, const std::string& kind) {
  std::vector<ViewSpan> out;
  const TextGridTier* t = tg.find_tier(kind);
  if (!t) return out;
  for (const auto& iv : t->intervals) out.push_back({iv.xmin, iv.xmax, iv.text});
  return out;
}

/// Whether the canonical `path` is the canonical folder `root` or lies inside it (by components:
/// /a/bc is not inside /a/b).
bool is_within(const fs::path& path, const fs::path& root) {
  auto p = path.begin();
  for (auto r = root.begin(); r != root.end(); ++r, ++p)
    if (p == path.end() || *p != *r) return false;
  return true;
}

/// Whether anything is at `file` (a dangling symlink counts: it is refused, not skipped).
bool present(const fs::path& file) {
  std::error_code ec;
  return fs::symlink_status(file, ec).type() != fs::file_type::not_found && !ec;
}

/// `file` resolved (symlinks followed): its canonical path, which must be a regular file inside the
/// canonical folder `root`. DataError naming `file` (and where it leads) otherwise.
std::string resolve_inside(const fs::path& file, const fs::path& root) {
  std::error_code ec;
  const fs::path real = fs::canonical(file, ec);
  if (ec == std::errc::too_many_symbolic_link_levels)
    throw DataError(file.string() + ": a symbolic link loop");
  if (ec)
    throw DataError(file.string() + ": " + (fs::is_symlink(file) ? "a symlink to nothing" : "not found"));
  if (!is_within(real, root))
    throw DataError(file.string() + ": resolves to " + real.string() + ", outside " + root.string() +
                    " (view serves only files inside the folders it is given)");
  if (!fs::is_regular_file(real)) throw DataError(file.string() + ": not a regular file");
  return real.string();
}

/// The first of `names` present in `dir`, resolved inside `root` ("" when none is there).
std::string first_present(const fs::path& dir, const std::vector<std::string>& names, const fs::path& root) {
  for (const auto& n : names)
    if (present(dir / n)) return resolve_inside(dir / n, root);
  return "";
}

/// A panel for `glb` (a path inside the canonical `root`), with the TextGrid and WAV beside it.
ViewPanel glb_panel(const fs::path& glb, const std::string& name, const std::string& source,
                    const fs::path& root) {
  ViewPanel p;
  p.name = name;
  p.source = source;
  p.root = root.string();
  p.glb = resolve_inside(glb, root);
  const GlbAnimationInfo info = inspect_glb_animation(p.glb);
  p.frames = info.frames;
  p.fps = info.fps;
  const fs::path dir = glb.parent_path();
  const std::string stem = glb.stem().string();
  p.textgrid = first_present(dir, {stem + ".TextGrid", "phones.TextGrid"}, root);
  p.wav = first_present(dir, {stem + ".wav", "speech.wav"}, root);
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

/// view.json's string `key` of `obj` (`fallback` when absent); DataError naming `where` otherwise.
std::string json_string(const std::string& vj, const nlohmann::json& obj, const std::string& key,
                        const std::string& fallback, const std::string& where) {
  if (!obj.contains(key)) return fallback;
  if (!obj[key].is_string())
    throw DataError(vj + ": " + where + " = " + quote(obj[key].dump()) + ": expected a string");
  return obj[key].get<std::string>();
}

/// The file that view.json's `key` of `obj` names (`fallback` when absent), a relative path resolved
/// against the canonical `view` folder: DataError naming view.json, the key (`where`) and the value
/// when it is absolute, climbs out with `..`, resolves outside `view`, or is no regular file.
std::string view_json_file(const std::string& vj, const nlohmann::json& obj, const std::string& key,
                           const std::string& fallback, const std::string& where, const fs::path& view) {
  const std::string v = json_string(vj, obj, key, fallback, where);
  const std::string at = vj + ": " + where + " = " + quote(v, 200);
  if (v.empty()) throw DataError(at + ": names no file");
  const fs::path rel(v);
  if (rel.has_root_name() || rel.has_root_directory())
    throw DataError(at + ": an absolute path (view.json names files inside view/ by relative paths)");
  const fs::path norm = rel.lexically_normal();
  if (!norm.empty() && *norm.begin() == "..") throw DataError(at + ": leaves view/ (`..`)");
  std::error_code ec;
  const fs::path real = fs::canonical(view / rel, ec);
  if (ec == std::errc::too_many_symbolic_link_levels)
    throw DataError(at + ": a symbolic link loop (" + (view / rel).string() + ")");
  if (ec) throw DataError(at + ": missing (" + (view / rel).string() + ")");
  if (!is_within(real, view))
    throw DataError(at + ": resolves to " + real.string() + ", outside " + view.string() +
                    " (view serves only files inside the folders it is given)");
  if (!fs::is_regular_file(real)) throw DataError(at + ": not a regular file");
  return real.string();
}

/// An evaluation folder's view/: panels per method (weights on the shared rig .glb) and GT. `root`
/// is the folder's canonical path; every file lies inside its view/.
bool add_evaluation_panels(const fs::path& dir, const fs::path& root, ViewSession& s) {
  if (!present(root / "view" / "view.json")) return false;
  std::error_code ec;
  const fs::path view = fs::canonical(root / "view", ec);
  if (ec || !is_within(view, root))
    throw DataError((root / "view").string() + ": resolves to " + (ec ? "nothing" : view.string()) +
                    ", outside " + root.string() +
                    " (view serves only files inside the folders it is given)");
  const std::string vj = resolve_inside(view / "view.json", view);
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_file_bytes(vj));
  } catch (const nlohmann::json::exception& e) {
    throw DataError(vj + ": not valid JSON (" + e.what() + ")");
  }
  if (!j.is_object()) throw DataError(vj + ": expected a JSON object");
  const std::string rig = view_json_file(vj, j, "rig", "rig.glb", "rig", view);
  inspect_glb_animation(rig);  // checked before it is served
  std::string tg = first_present(view, {"phones.TextGrid"}, view);
  std::vector<ViewSpan> phones, words;
  if (!tg.empty()) {
    const TextGrid g = read_textgrid(tg);
    phones = tier_spans(g, "phones");
    words = tier_spans(g, "words");
  }
  const std::string wav = first_present(view, {"speech.wav"}, view);
  if (!j.contains("panels") || !j["panels"].is_array() || j["panels"].empty())
    throw DataError(vj + ": no panels");
  double fps = 0;
  if (j.contains("fps")) {
    if (!j["fps"].is_number())
      throw DataError(vj + ": fps = " + quote(j["fps"].dump()) + ": expected a number");
    fps = j["fps"].get<double>();
  }
  for (size_t k = 0; k < j["panels"].size(); ++k) {
    const auto& pj = j["panels"][k];
    const std::string at = "panels[" + std::to_string(k) + "]";
    if (!pj.is_object()) throw DataError(vj + ": " + at + ": expected an object");
    ViewPanel p;
    p.name = json_string(vj, pj, "name", "", at + ".name");
    p.source = dir.string();
    p.root = root.string();
    p.subject = json_string(vj, pj, "subject", "", at + ".subject");
    p.weights = view_json_file(vj, pj, "weights", "", at + ".weights", view);
    p.rig_glb = rig;
    if (pj.contains("frames") && !pj["frames"].is_number_integer())
      throw DataError(vj + ": " + at + ".frames = " + quote(pj["frames"].dump()) + ": expected an integer");
    p.frames = pj.value("frames", int64_t{0});
    p.fps = fps;
    p.metrics = pj.contains("metrics") ? pj["metrics"] : nlohmann::json();
    if (pj.contains("ground_truth") && !pj["ground_truth"].is_boolean())
      throw DataError(vj + ": " + at + ".ground_truth = " + quote(pj["ground_truth"].dump()) +
                      ": expected true or false");
    p.ground_truth = pj.value("ground_truth", false);
    p.textgrid = tg;
    p.phones = phones;
    p.words = words;
    p.wav = wav;
    s.panels.push_back(std::move(p));
  }
  s.title = json_string(vj, j, "title", folder_name(dir), "title");
  return true;
}

}  // namespace view_session_detail

GlbAnimationInfo inspect_glb_animation(const std::string& path) {
  if (!fs::exists(path)) throw DataError(path + ": file not found");
  if (!fs::is_regular_file(path)) throw DataError(path + ": not a file");
  // A .glb's length field is 32-bit: a larger file is not one (and is not read into memory to say so).
  if (const uintmax_t size = fs::file_size(path); size > 0xFFFFFFFFu)
    throw DataError(path + ": " + std::to_string(size) + " bytes, more than a .glb can hold (4 GiB)");
  return inspect_glb_bytes(read_file_bytes(path), path);
}

ViewSession build_view_session(const std::vector<std::string>& paths) {
  using namespace view_session_detail;
  ViewSession s;
  if (paths.empty())
    throw DataError("view: give at least one PATH (an export folder, a .glb, an evaluation folder)");
  for (const std::string& path : paths) {
    const fs::path p(path);
    if (!fs::exists(p)) throw DataError(path + ": not found");
    // The folder given (the .glb's, for a .glb): every file served is resolved inside it.
    if (fs::is_regular_file(p)) {
      if (p.extension() != ".glb")
        throw DataError(path + ": not a .glb (give a .glb, an export folder or an evaluation folder)");
      const fs::path real = fs::canonical(p);
      const std::string parent = folder_name(fs::absolute(p).parent_path());
      s.panels.push_back(
          glb_panel(real, p.stem() == "animation" ? parent : p.stem().string(), path, real.parent_path()));
      continue;
    }
    if (!fs::is_directory(p))
      throw DataError(path +
                      ": not a file or folder (give a .glb, an export folder or an evaluation folder)");
    const fs::path root = fs::canonical(p);
    if (present(root / "animation.glb")) {
      s.panels.push_back(glb_panel(root / "animation.glb", folder_name(p), path, root));
      continue;
    }
    if (add_evaluation_panels(p, root, s)) continue;
    std::vector<fs::path> subs;
    for (const auto& e : fs::directory_iterator(root))
      if (e.is_directory() && present(e.path() / "animation.glb")) subs.push_back(e.path());
    std::sort(subs.begin(), subs.end());
    if (subs.empty()) {
      const bool evaluation = fs::is_regular_file(p / "results.json");
      throw DataError(
          path + (evaluation ? ": an evaluation folder without view/ (written by evaluate since the viewer "
                               "came: evaluate it again)"
                             : ": no animation.glb here or in its subfolders (export with --formats glb)"));
    }
    for (const auto& sub : subs)
      s.panels.push_back(glb_panel(sub / "animation.glb", folder_name(sub), path, root));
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

std::vector<std::string> ViewSession::folders() const {
  std::vector<std::string> out;
  for (const auto& p : panels)
    if (!p.root.empty() && std::find(out.begin(), out.end(), p.root) == out.end()) out.push_back(p.root);
  return out;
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
