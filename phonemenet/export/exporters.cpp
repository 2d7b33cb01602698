#include "phonemenet/export/exporters.h"

#include <torch/torch.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <set>

#include "datasets/rig.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/export/gltf.h"
#include "phonemenet/export/image.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/text/speech.h"

namespace phonemenet {

namespace exporters_detail {

namespace fs = std::filesystem;

bool has(const std::vector<std::string>& formats, const std::string& f) {
  return std::find(formats.begin(), formats.end(), f) != formats.end();
}

std::vector<PhoneSpan> phone_spans(const G2pResult& timing) {
  std::vector<PhoneSpan> out;
  for (const G2pPhone& p : timing.phones) out.push_back({p.phone, p.start, p.end});
  return out;
}

std::vector<PhoneSpan> textgrid_phones(const std::string& path) {
  std::vector<PhoneSpan> out;
  if (!fs::exists(path)) return out;
  TextGrid tg = read_textgrid(path);
  const TextGridTier* tier = tg.find_tier("phones");
  if (!tier) return out;
  for (const TextGridInterval& iv : tier->intervals) out.push_back({iv.text, iv.xmin, iv.xmax});
  return out;
}

// Linear resampling along dim 0 from `from_fps` to `to_fps` (x [T, ...]).
torch::Tensor resample(const torch::Tensor& x, double from_fps, double to_fps) {
  if (std::abs(from_fps - to_fps) < 1e-9 || x.size(0) < 2) return x;
  const int64_t T0 = x.size(0);
  const int64_t T = static_cast<int64_t>(std::floor((T0 - 1) * to_fps / from_fps + 1e-9)) + 1;
  torch::Tensor s = torch::arange(T, torch::kFloat64) * (from_fps / to_fps);
  torch::Tensor i0 = s.floor().clamp(0, T0 - 1).to(torch::kInt64);
  torch::Tensor i1 = (i0 + 1).clamp_max(T0 - 1);
  std::vector<int64_t> shape(static_cast<size_t>(x.dim()), 1);
  shape[0] = T;
  torch::Tensor a = (s - i0.to(torch::kFloat64)).to(x.scalar_type()).view(shape);
  return x.index_select(0, i0) * (1 - a) + x.index_select(0, i1) * a;
}

torch::Tensor read_sequence(const fs::path& dir) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (starts_with(name, "frame_") && (ends_with(name, ".obj") || ends_with(name, ".ply"))) {
      files.push_back(e.path());
    }
  }
  std::sort(files.begin(), files.end());
  std::vector<torch::Tensor> frames;
  for (const fs::path& f : files) frames.push_back(read_mesh(f.string()).vertices);
  return frames.empty() ? torch::Tensor() : torch::stack(frames);
}

}  // namespace exporters_detail

const std::vector<std::string>& export_format_names() {
  static const std::vector<std::string> names = {"npy", "obj", "ply", "csv", "wav", "glb", "mp4"};
  return names;
}

std::vector<std::string> parse_export_formats(const std::string& comma_list) {
  std::vector<std::string> out;
  for (const std::string& raw : split(comma_list, ',')) {
    const std::string f = to_lower(trim(raw));
    if (f.empty()) continue;
    if (f == "all") return export_format_names();
    if (!exporters_detail::has(export_format_names(), f)) {
      throw DataError("unknown export format " + quote(f) + " (known: " + join(export_format_names(), ", ") +
                      ", all)");
    }
    if (!exporters_detail::has(out, f)) out.push_back(f);
  }
  if (out.empty())
    throw DataError("no export format given (known: " + join(export_format_names(), ", ") + ")");
  return out;
}

G2pResult retime_to_frames(const G2pResult& timing, int64_t num_frames, double fps) {
  if (timing.phones.empty()) throw DataError("retime: the timing has no phones");
  if (num_frames < 0 || !(fps > 0)) throw DataError("retime: bad frame count or fps");
  G2pResult out = timing;
  std::vector<int64_t> frames = timing.frames;
  if (frames.size() != timing.phones.size() || std::abs(timing.fps - fps) > 1e-9) {
    std::vector<double> seconds;
    for (const G2pPhone& p : timing.phones) seconds.push_back(p.end - p.start);
    frames = durations_to_frames(seconds, static_cast<int>(std::lround(fps)));
  }
  int64_t diff = num_frames;
  for (int64_t f : frames) diff -= f;
  for (size_t i = frames.size(); i-- > 0 && diff != 0;) {  // fix the sum from the end
    const int64_t change = std::max(-frames[i], diff);
    frames[i] += change;
    diff -= change;
  }
  int64_t at = 0;
  for (size_t i = 0; i < frames.size(); ++i) {
    out.phones[i].start = at / fps;
    at += frames[i];
    out.phones[i].end = at / fps;
  }
  for (G2pWord& w : out.words) {
    if (w.num_phones <= 0 || w.first_phone < 0 ||
        static_cast<size_t>(w.first_phone + w.num_phones) > out.phones.size()) {
      continue;
    }
    w.start = out.phones[static_cast<size_t>(w.first_phone)].start;
    w.end = out.phones[static_cast<size_t>(w.first_phone + w.num_phones - 1)].end;
  }
  out.frames = frames;
  out.total_seconds = num_frames / fps;
  out.fps = static_cast<int>(std::lround(fps));
  return out;
}

namespace exporters_detail {

/// The first entry under `dir` that an export does not write ("" when every entry is an export's).
/// The marker every staged export carries: a folder with it is an export of ours.
constexpr const char* kExportMarker = ".phonemenet-export";

bool is_partial_name(const std::string& n) {
  return !n.empty() && n[0] == '.' && n.find(".partial-") != std::string::npos;
}

/// The first entry under `dir` that an export does not write ("" when every entry is an export's):
/// the layout's files, obj/ and ply/ holding frame_*.obj|ply, numbered utt*/ and sample*/ folders,
/// and partial files of an interrupted render.
std::string stranger_in_export(const std::filesystem::path& dir) {
  static const std::set<std::string> files = {
      "deltas.npy",        "vertices.npy",    "faces.npy",  "render_faces.npy", "mask.npy",
      "framing.npy",       "arkit.csv",       "speech.wav", "animation.glb",    "video.mp4",
      "contact_sheet.png", "phones.TextGrid", kExportMarker};
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (e.is_symlink()) return e.path().string();
    if (e.is_directory()) {
      if (n == "obj" || n == "ply") {
        for (const auto& f : std::filesystem::directory_iterator(e.path())) {
          const std::string fn = f.path().filename().string();
          if (!f.is_regular_file() || fn.rfind("frame_", 0) != 0 || f.path().extension() != "." + n)
            return f.path().string();
        }
        continue;
      }
      const bool numbered = (n.rfind("utt", 0) == 0 || n.rfind("sample", 0) == 0) &&
                            n.size() > (n[0] == 'u' ? 3U : 6U) &&
                            n.find_first_not_of("0123456789", n[0] == 'u' ? 3 : 6) == std::string::npos;
      if (!numbered) return e.path().string();
      const std::string inner = stranger_in_export(e.path());
      if (!inner.empty()) return inner;
    } else if (!files.count(n) && !is_partial_name(n)) {
      return e.path().string();
    }
  }
  return "";
}

/// Why the existing folder `f` must not be replaced by an export ("" when it may be): it is ours
/// when it is empty or carries the marker; a folder of export-named files without the marker (an
/// export from before the marker) must also hold deltas.npy or vertices.npy, so that a folder of
/// the user's own speech.wav or video.mp4 is never taken for one.
std::string not_replaceable(const std::filesystem::path& f) {
  namespace fs = std::filesystem;
  if (fs::is_symlink(f)) return f.string() + " is a symbolic link; give the folder it points to";
  if (!fs::exists(f)) return "";
  if (!fs::is_directory(f)) return f.string() + " exists and is not a folder";
  if (fs::is_empty(f) || fs::exists(f / kExportMarker)) {
    const std::string stranger = fs::exists(f / kExportMarker) ? stranger_in_export(f) : "";
    if (stranger.empty()) return "";
    return f.string() + ": the folder holds " + quote(stranger) + ", which is not part of an export";
  }
  const std::string stranger = stranger_in_export(f);
  if (!stranger.empty())
    return f.string() + ": the folder holds " + quote(stranger) + ", which is not part of an export";
  bool has_motion = fs::exists(f / "deltas.npy") || fs::exists(f / "vertices.npy");
  for (const auto& e : fs::directory_iterator(f))
    if (e.is_directory() && e.path().filename() != "obj" && e.path().filename() != "ply")
      has_motion = has_motion || fs::exists(e.path() / "deltas.npy") ||
                   fs::exists(e.path() / "vertices.npy") || fs::exists(e.path() / kExportMarker);
  if (!has_motion)
    return f.string() +
           ": the folder holds files with an export's names but no deltas.npy/vertices.npy, so it "
           "may be yours";
  return "";
}

}  // namespace exporters_detail

StagedDir::StagedDir(const std::string& final_dir) : final_(final_dir) {
  namespace fs = std::filesystem;
  if (final_dir.empty()) throw DataError("export: the output folder is empty");
  fs::path f = fs::path(final_dir).lexically_normal();
  if (f.filename().empty()) f = f.parent_path();  // "out/" -> "out"
  if (f.empty() || f.filename() == "." || f.filename() == "..")
    throw DataError("export: --out " + quote(final_dir) + ": give a folder of its own for the output");
  final_ = f.string();
  const std::string why = exporters_detail::not_replaceable(f);
  if (!why.empty())
    throw DataError(why +
                    "; an export replaces its folder whole, so choose an empty or new folder (nothing was "
                    "written)");
  const fs::path parent = f.has_parent_path() ? f.parent_path() : fs::path(".");
  std::error_code ec;
  fs::create_directories(parent, ec);
  if (ec) throw DataError(parent.string() + ": cannot create the output's parent folder: " + ec.message());
  staging_ = (parent / ("." + f.filename().string() + ".partial-" + std::to_string(::getpid()))).string();
  fs::remove_all(staging_, ec);
  fs::create_directories(staging_, ec);
  if (ec) throw DataError(staging_ + ": cannot create the staging folder: " + ec.message());
  write_file_bytes((fs::path(staging_) / exporters_detail::kExportMarker).string(),
                   "written by phonemenet; this folder is replaced whole by the next export into it\n");
}

StagedDir::~StagedDir() {
  if (committed_) return;
  std::error_code ec;
  std::filesystem::remove_all(staging_, ec);
}

std::string StagedDir::final_path(const std::string& p) const {
  if (p.compare(0, staging_.size(), staging_) == 0) return final_ + p.substr(staging_.size());
  return p;
}

bool StagedDir::contains(const std::string& path) const {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path p = fs::weakly_canonical(path, ec), f = fs::weakly_canonical(final_, ec);
  const std::string ps = p.string(), fs_ = f.string();
  return ps.compare(0, fs_.size(), fs_) == 0 && (ps.size() == fs_.size() || ps[fs_.size()] == '/');
}

void StagedDir::commit() {
  namespace fs = std::filesystem;
  std::error_code ec;
  // Checked again: the user may have put something into the folder while the export ran.
  const std::string why = exporters_detail::not_replaceable(final_);
  if (!why.empty()) throw DataError(why + "; the new export was not moved into place");
  std::string old;
  if (fs::exists(final_)) {
    old = staging_ + ".old";
    fs::remove_all(old, ec);
    fs::rename(final_, old, ec);
    if (ec) throw DataError(final_ + ": cannot move the earlier output aside: " + ec.message());
  }
  fs::rename(staging_, final_, ec);
  if (ec) {
    const std::string why_move = ec.message();
    std::string where;
    if (!old.empty()) {
      fs::rename(old, final_, ec);  // put the earlier output back
      if (ec) where = "; the earlier output is in " + old;
    }
    throw DataError(final_ + ": cannot move the finished output into place: " + why_move + where);
  }
  committed_ = true;
  if (!old.empty()) fs::remove_all(old, ec);
}

ExportReport export_animation(const std::string& dir, const BlendshapeRig& rig, const AnimationExport& anim,
                              const ExportOptions& options) {
  namespace fs = std::filesystem;
  const auto& formats = options.formats;
  const int64_t width = rig.num_masked_vertices() * 3;
  if (!anim.deltas.defined() || anim.deltas.dim() != 2 || anim.deltas.size(1) != width ||
      anim.deltas.size(0) < 1) {
    throw DataError("export: deltas must be [T, " + std::to_string(width) + "] (T >= 1) for rig '" +
                    rig.name() + "'");
  }
  if (!(options.fps > 0)) throw DataError("export: fps must be > 0");
  // Never write a mesh made of NaN: fail before the first file.
  if (!torch::isfinite(anim.deltas).all().item<bool>()) {
    const int64_t bad = anim.deltas.numel() - torch::isfinite(anim.deltas).sum().item<int64_t>();
    throw DataError("export: the animation holds " + std::to_string(bad) + " non-finite value(s) of " +
                    std::to_string(anim.deltas.numel()) +
                    " (NaN or infinite model weights or inputs); nothing was "
                    "written to " +
                    dir);
  }
  if (anim.weights.defined() && !torch::isfinite(anim.weights).all().item<bool>())
    throw DataError("export: the ARKit weights hold non-finite values; nothing was written to " + dir);
  const bool need_faces = exporters_detail::has(formats, "obj") || exporters_detail::has(formats, "ply") ||
                          exporters_detail::has(formats, "glb") || exporters_detail::has(formats, "mp4");
  const bool has_faces = rig.faces().defined() && rig.faces().numel() > 0;
  if (need_faces && !has_faces) {
    throw DataError("export: formats obj/ply/glb/mp4 need a mesh with faces, and rig '" + rig.name() +
                    "' has none (use npy or csv)");
  }
  const bool has_timing = !anim.timing.phones.empty();
  if (exporters_detail::has(formats, "wav") && !has_timing) {
    throw DataError("export: format wav needs a phone timing");
  }
  if (exporters_detail::has(formats, "mp4")) {  // fail before writing anything
    find_ffmpeg(options.render.ffmpeg);
    check_osmesa_available();
  }
  fs::create_directories(dir);
  const fs::path root(dir);
  ExportReport report;
  const int64_t T = anim.deltas.size(0);
  report.frames = T;
  report.seconds = T / options.fps;
  torch::Tensor deltas = anim.deltas.to(torch::kFloat32).contiguous();
  torch::Tensor vertices = rig.apply_deltas(deltas);  // [T, V, 3]
  const G2pResult timing = has_timing ? retime_to_frames(anim.timing, T, options.fps) : G2pResult{};
  auto add = [&](const fs::path& p) { report.files.push_back(p.string()); };

  if (has_timing) {
    write_textgrid((root / "phones.TextGrid").string(), timing_textgrid(timing));
    add(root / "phones.TextGrid");
  }
  if (exporters_detail::has(formats, "npy")) {
    write_npy((root / "deltas.npy").string(), deltas);
    write_npy((root / "vertices.npy").string(), vertices);
    write_npy((root / "mask.npy").string(), rig.mask());
    write_npy((root / "framing.npy").string(), rig_framing_indices(rig));
    add(root / "deltas.npy");
    add(root / "vertices.npy");
    add(root / "mask.npy");
    add(root / "framing.npy");
    if (has_faces) {
      write_npy((root / "faces.npy").string(), rig.faces().to(torch::kInt64));
      add(root / "faces.npy");
      torch::Tensor drawn = rig_render_faces(rig);
      if (drawn.size(0) != rig.faces().size(0)) {
        write_npy((root / "render_faces.npy").string(), drawn.to(torch::kInt64));
        add(root / "render_faces.npy");
      }
    }
  }
  for (const char* ext : {"obj", "ply"}) {
    if (!exporters_detail::has(formats, ext)) continue;
    write_mesh_sequence((root / ext).string(), vertices, rig.faces(), ext);
    add(root / ext);
  }
  torch::Tensor weights = anim.weights;
  if (!weights.defined() &&
      (exporters_detail::has(formats, "csv") || exporters_detail::has(formats, "glb"))) {
    report.solve = solve_arkit_weights(deltas, rig, options.solve);
    report.solved = true;
    weights = report.solve.weights;
  }
  if (weights.defined() && (weights.dim() != 2 || weights.size(0) != T || weights.size(1) != 52)) {
    throw DataError("export: weights must be [" + std::to_string(T) + ", 52]");
  }
  if (exporters_detail::has(formats, "csv")) {
    write_llf_csv((root / "arkit.csv").string(), weights.clamp(0, 1), options.fps, {}, 60);
    add(root / "arkit.csv");
  }
  std::string wav;
  if (exporters_detail::has(formats, "wav") || (exporters_detail::has(formats, "mp4") && has_timing)) {
    wav = (root / "speech.wav").string();
    write_wav(wav, synthesize_speech(timing));
    if (exporters_detail::has(formats, "wav")) add(wav);
  }
  if (exporters_detail::has(formats, "glb")) {
    GlbOptions glb;
    glb.fps = options.fps;
    write_glb((root / "animation.glb").string(), rig, weights, glb);
    add(root / "animation.glb");
  }
  if (exporters_detail::has(formats, "mp4")) {
    RenderTrack track{vertices, rig_render_faces(rig), rig_framing(rig), anim.label};
    RenderOptions ro = options.render;
    ro.fps = options.fps;
    const std::vector<PhoneSpan> phones =
        has_timing ? exporters_detail::phone_spans(timing) : std::vector<PhoneSpan>{};
    render_video({track}, (root / "video.mp4").string(), wav, phones, ro);
    add(root / "video.mp4");
    write_png((root / "contact_sheet.png").string(),
              render_contact_sheet({track}, phones, options.keyframes, ro));
    add(root / "contact_sheet.png");
  }
  return report;
}

torch::Tensor rig_render_faces(const BlendshapeRig& rig) {
  torch::Tensor faces = rig.faces();
  if (rig.name() != "ict_facekit" || !faces.defined() || faces.numel() == 0) return faces;
  constexpr int64_t kFirstTransparentVertex = 24591;  // ICT-FaceKit README: eyeballs end at 24590
  torch::Tensor keep = (faces < kFirstTransparentVertex).all(1);
  return faces.index({keep});
}

torch::Tensor rig_framing_indices(const BlendshapeRig& rig) {
  for (const char* region : {"narrow_face", "face"}) {
    if (rig.has_region(region)) return rig.region(region);
  }
  return rig.mask();
}

torch::Tensor rig_framing(const BlendshapeRig& rig) {
  return rig.neutral().index_select(0, rig_framing_indices(rig));
}

RenderInput load_render_input(const std::string& path, const BlendshapeRig* rig, double fps) {
  namespace fs = std::filesystem;
  RenderInput in;
  const fs::path p(path);
  in.track.label = p.filename().empty() ? p.parent_path().filename().string() : p.filename().string();
  if (fs::is_regular_file(p) && to_lower(p.extension().string()) == ".csv") {
    if (!rig) throw DataError("render: " + quote(path) + " holds ARKit weights: give the rig (--rig)");
    LlfTake take = read_llf_csv(path);
    torch::Tensor w = exporters_detail::resample(take.weights, take.fps, fps);
    in.track.vertices = rig->apply(w);
    in.track.faces = rig_render_faces(*rig);
    in.track.framing = rig_framing(*rig);
    in.track.label = p.stem().string();
    fs::path stem = p;
    stem.replace_extension("");
    in.phones = exporters_detail::textgrid_phones(stem.string() + ".TextGrid");
    if (fs::exists(stem.string() + ".wav")) in.wav = stem.string() + ".wav";
    return in;
  }
  if (!fs::is_directory(p)) {
    throw DataError("render: " + quote(path) + " is neither an export directory nor a Live Link Face .csv");
  }
  torch::Tensor mask;
  for (const char* name : {"framing.npy", "mask.npy"}) {
    if (!mask.defined() && fs::exists(p / name)) mask = read_npy((p / name).string()).to(torch::kInt64);
  }
  if (fs::exists(p / "vertices.npy") && fs::exists(p / "faces.npy")) {
    in.track.vertices = read_npy((p / "vertices.npy").string()).to(torch::kFloat32);
    const fs::path faces = fs::exists(p / "render_faces.npy") ? p / "render_faces.npy" : p / "faces.npy";
    in.track.faces = read_npy(faces.string()).to(torch::kInt64);
  } else if (fs::exists(p / "deltas.npy") && rig) {
    in.track.vertices = rig->apply_deltas(read_npy((p / "deltas.npy").string()).to(torch::kFloat32));
    in.track.faces = rig_render_faces(*rig);
    in.track.framing = rig_framing(*rig);
  } else {
    for (const fs::path& d : {p / "obj", p / "ply", p}) {
      if (!fs::is_directory(d)) continue;
      torch::Tensor v = exporters_detail::read_sequence(d);
      if (!v.defined()) continue;
      in.track.vertices = v;
      fs::path first;
      for (const auto& e : fs::directory_iterator(d)) {
        const std::string name = e.path().filename().string();
        if (starts_with(name, "frame_") && (first.empty() || e.path() < first)) first = e.path();
      }
      in.track.faces = read_mesh(first.string()).faces;
      break;
    }
  }
  if (!in.track.vertices.defined()) {
    throw DataError(
        "render: " + quote(path) +
        " has no vertices.npy + faces.npy, no deltas.npy (with --rig) and no frame_*.obj|ply meshes");
  }
  if (in.track.vertices.dim() != 3 || in.track.vertices.size(2) != 3) {
    throw DataError("render: " + quote(path) + ": vertices must be [T, V, 3]");
  }
  if (mask.defined() && mask.numel() > 0 && mask.max().item<int64_t>() < in.track.vertices.size(1)) {
    in.track.framing = in.track.vertices[0].index_select(0, mask);
  }
  in.phones = exporters_detail::textgrid_phones((p / "phones.TextGrid").string());
  if (fs::exists(p / "speech.wav")) in.wav = (p / "speech.wav").string();
  return in;
}

}  // namespace phonemenet
