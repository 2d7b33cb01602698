#include "evaluation/methods.h"

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <set>
#include <sstream>

#include "datasets/cache.h"
#include "datasets/corpus_files.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/mesh.h"
#include "phonemenet/formats/npy.h"
#include "phonemenet/modules/duration_adapter.h"
#include "phonemenet/text/g2p.h"
#include "phonemenet/text/phones.h"

namespace phonemenet {

namespace methods_detail {

namespace fs = std::filesystem;

std::string file_stem_of(const std::string& id) {
  std::string s;
  for (size_t i = 0; i < id.size(); ++i) {
    if (id[i] == '/')
      s += "__";
    else
      s += id[i];
  }
  return s;
}

std::vector<int64_t> to_delta_indices(const std::vector<int64_t>& full, const torch::Tensor& vertex_map) {
  // vertex_map is ascending: position of each full index that is a delta vertex.
  const auto* m = vertex_map.data_ptr<int64_t>();
  const int64_t n = vertex_map.size(0);
  std::vector<int64_t> out;
  for (int64_t v : full) {
    const int64_t* it = std::lower_bound(m, m + n, v);
    if (it != m + n && *it == v) out.push_back(it - m);
  }
  return out;
}

/// Frame layout of the paper's duration adapter applied to keyframes [S, D] -> [Σd, D].
torch::Tensor layout_keyframes(const torch::Tensor& keys, const std::vector<int64_t>& durations) {
  const AdapterPlan plan = plan_adapter(durations, AdapterMode::kInterpolate);
  const auto T = static_cast<int64_t>(plan.first.size());
  if (T == 0) return torch::zeros({0, keys.size(1)}, keys.options());
  const torch::Tensor first = torch::tensor(plan.first, torch::kInt64);
  const torch::Tensor second = torch::tensor(plan.second, torch::kInt64);
  const torch::Tensor alpha = torch::tensor(plan.alpha, torch::kFloat64).to(keys.scalar_type()).unsqueeze(1);
  return keys.index_select(0, first) * (1 - alpha) + keys.index_select(0, second) * alpha;
}

/// The lip-sync sets of the space (make_eval_space's comment): declared by the rig or derived.
LipSyncRegions lipsync_regions(const BlendshapeRig& rig, const EvalSpace& sp) {
  LipSyncRegions out;
  const torch::Tensor tpl = sp.templates.at(0).index_select(0, sp.vertex_map).to(torch::kFloat64);
  auto mean_of = [&](const std::vector<int64_t>& set) {
    return tpl.index_select(0, torch::tensor(set, torch::kInt64)).mean(0);
  };
  const torch::Tensor dir = mean_of(sp.regions.upper_face) - mean_of(sp.regions.lips);
  out.axis = static_cast<int>(dir.abs().argmax().item<int64_t>());
  out.up = dir[out.axis].item<double>() >= 0 ? 1.0 : -1.0;
  const char* names[4] = {"lip_inner_upper", "lip_inner_lower", "mouth_corner_left", "mouth_corner_right"};
  std::vector<int64_t>* sets[4] = {&out.upper, &out.lower, &out.corner_left, &out.corner_right};
  bool declared = true;
  for (const char* n : names) declared = declared && rig.has_region(n);
  const char axes[] = "xyz";
  const std::string axis_text = std::string(out.up > 0 ? "+" : "-") + axes[out.axis];
  if (declared) {
    for (int i = 0; i < 4; ++i) {
      const torch::Tensor full = rig.region(names[i]).to(torch::kInt64).contiguous();
      *sets[i] = to_delta_indices(
          std::vector<int64_t>(full.data_ptr<int64_t>(), full.data_ptr<int64_t>() + full.numel()),
          sp.vertex_map);
      if (sets[i]->empty())
        throw DataError("evaluate: region " + quote(names[i]) + " of rig " + quote(rig.name()) +
                        " has no animated (masked) vertex");
    }
    out.source = "declared by rig " + quote(rig.name()) +
                 " (lip_inner_upper/lower, mouth_corner_left/right); up " + axis_text;
    return out;
  }
  // Derived from the lip region.
  const std::vector<int64_t>& lips = sp.regions.lips;
  const torch::Tensor p = tpl.index_select(0, torch::tensor(lips, torch::kInt64));
  int h = -1;
  double extent = -1;
  for (int a = 0; a < 3; ++a) {
    if (a == out.axis) continue;
    const double e = (p.select(1, a).max() - p.select(1, a).min()).item<double>();
    if (e > extent) extent = e, h = a;
  }
  const double hc = 0.5 * (p.select(1, h).max() + p.select(1, h).min()).item<double>();
  std::vector<std::pair<double, int64_t>> band;  // (height, vertex)
  int64_t lo_i = 0, hi_i = 0;
  for (size_t i = 0; i < lips.size(); ++i) {
    const auto r = static_cast<int64_t>(i);
    const double x = p[r][h].item<double>();
    if (x < p[lo_i][h].item<double>()) lo_i = r;
    if (x > p[hi_i][h].item<double>()) hi_i = r;
    if (std::abs(x - hc) <= 0.15 * extent) band.emplace_back(out.up * p[r][out.axis].item<double>(), lips[i]);
  }
  double mean_height = 0;
  for (const auto& b : band) mean_height += b.first;
  mean_height /= std::max<double>(1, static_cast<double>(band.size()));
  std::vector<std::pair<double, int64_t>> upper, lower;
  for (const auto& b : band) (b.first >= mean_height ? upper : lower).push_back(b);
  std::sort(upper.begin(), upper.end());  // lowest first
  std::sort(lower.begin(), lower.end(),
            [](const auto& a, const auto& b) { return a.first > b.first; });  // highest first
  for (auto* side : {&upper, &lower}) {
    const size_t keep = std::max<size_t>(1, side->size() / 4);
    std::vector<int64_t>& dst = side == &upper ? out.upper : out.lower;
    for (size_t i = 0; i < std::min(keep, side->size()); ++i) dst.push_back((*side)[i].second);
    std::sort(dst.begin(), dst.end());
  }
  out.corner_left = {lips[static_cast<size_t>(hi_i)]};
  out.corner_right = {lips[static_cast<size_t>(lo_i)]};
  out.source =
      "derived from region " + quote(sp.lip_region) + " of rig " + quote(rig.name()) +
      " (approximate; declare lip_inner_upper, lip_inner_lower, mouth_corner_left, mouth_corner_right "
      "in the rig's regions file); up " +
      axis_text;
  return out;
}

class ZeroMethod : public Method {
 public:
  explicit ZeroMethod(int64_t dim) : dim_(dim) {}
  const std::string& name() const override { return name_; }
  bool deterministic() const override { return true; }
  torch::Tensor predict(const TestSequence& seq, int64_t /*k*/) override {
    return torch::zeros({1, seq.frames, dim_}, torch::kFloat);
  }
  std::string source() const override { return "neutral face (zero deltas)"; }

 private:
  std::string name_ = "zero";
  int64_t dim_;
};

class PhonemeMeanMethod : public Method {
 public:
  /// stressed: keyed by the phone as the alignment spells it (AA1, AA0, ...), falling back to its
  /// stress-free pool; otherwise keyed by the stress-free phone alone (phoneme_mean_unstressed).
  PhonemeMeanMethod(const EvalSpace& space, bool stressed)
      : name_(stressed ? "phoneme_mean" : "phoneme_mean_unstressed"), stressed_(stressed) {
    const PreparedCorpus& c = *space.corpus;
    std::map<std::string, std::pair<torch::Tensor, int64_t>> sums;  // phone -> (Σ motion [M] f64, frames)
    torch::Tensor total;
    int64_t total_frames = 0;
    for (int64_t i : c.indices(Split::kTrain)) {
      const Sample& s = c.samples[static_cast<size_t>(i)];
      const torch::Tensor m = s.motion().to(torch::kFloat64);
      if (!total.defined()) total = torch::zeros({m.size(1)}, torch::kFloat64);
      int64_t start = 0;
      for (size_t p = 0; p < s.durations.size(); ++p) {
        const int64_t d = s.durations[p];
        if (d > 0) {
          const torch::Tensor part = m.narrow(0, start, d).sum(0);
          auto it = sums.find(s.phones[p]);
          if (it == sums.end()) {
            sums.emplace(s.phones[p], std::make_pair(part, d));
          } else {
            it->second.first += part;
            it->second.second += d;
          }
          total += part;
          total_frames += d;
        }
        start += d;
      }
    }
    if (total_frames == 0)
      throw DataError("phoneme_mean: the training split has no aligned frames (no phones with durations)");
    // Stress-less pools for unseen stressed variants.
    std::map<std::string, std::pair<torch::Tensor, int64_t>> pooled;
    for (const auto& [phone, v] : sums) {
      auto& e = pooled[strip_stress(phone)];
      if (!e.first.defined())
        e = {v.first.clone(), v.second};
      else {
        e.first += v.first;
        e.second += v.second;
      }
    }
    // Means in motion space; ARKit weights -> deltas is linear, so the mean delta is the rig's
    // deltas of the mean weights (one GEMM for the whole table).
    std::vector<torch::Tensor> rows;
    auto add = [&](const std::string& key, const torch::Tensor& sum, int64_t n) {
      index_[key] = static_cast<int64_t>(rows.size());
      rows.push_back((sum / static_cast<double>(n)).to(torch::kFloat));
    };
    for (const auto& [phone, v] : sums) add(phone, v.first, v.second);
    for (const auto& [phone, v] : pooled) add("~" + phone, v.first, v.second);
    add("~~all", total, total_frames);
    torch::Tensor table = torch::stack(rows);
    if (c.motion_kind == "weights") table = space.rig->deltas(table);
    TORCH_CHECK(table.size(1) == space.dim(), "phoneme_mean: table has ", table.size(1),
                " values per row, expected ", space.dim());
    table_ = table.contiguous();
    phones_ = static_cast<int64_t>(sums.size());
    pools_ = static_cast<int64_t>(pooled.size());
  }
  const std::string& name() const override { return name_; }
  bool deterministic() const override { return true; }
  torch::Tensor predict(const TestSequence& seq, int64_t /*k*/) override {
    std::vector<int64_t> rows;
    rows.reserve(seq.phones.size());
    for (const auto& p : seq.phones) {
      auto it = stressed_ ? index_.find(p) : index_.end();
      if (it == index_.end()) it = index_.find("~" + strip_stress(p));
      if (it == index_.end()) it = index_.find("~~all");
      rows.push_back(it->second);
    }
    const torch::Tensor keys = table_.index_select(0, torch::tensor(rows, torch::kInt64));
    return layout_keyframes(keys, seq.durations).unsqueeze(0).contiguous();
  }
  std::string source() const override {
    return stressed_ ? "per-phoneme mean delta of the training split (" + std::to_string(phones_) + " phones)"
                     : "per-phoneme mean delta of the training split, stress ignored (" +
                           std::to_string(pools_) + " phones)";
  }

 private:
  std::string name_;
  bool stressed_;
  int64_t pools_ = 0;
  std::map<std::string, int64_t> index_;
  torch::Tensor table_;  // [rows, D]
  int64_t phones_ = 0;
};

struct ExternalSpec {
  std::string kind;  // deltas | positions
  int64_t vertices = 0;
  int64_t samples = 1;
};

ExternalSpec read_method_yaml(const std::string& path) {
  if (!fs::is_regular_file(path))
    throw DataError(path + ": missing (every prediction folder needs a method.yaml)");
  const ConfigSource src = load_config_file(path);
  ConfigReader r(src);
  ExternalSpec spec;
  spec.kind = r.choice("kind", "deltas", {"deltas", "positions"});
  spec.vertices = r.required<int64_t>("vertices");
  spec.samples = r.get<int64_t>("samples", 1);
  r.get<std::string>("name", "");
  r.get<std::string>("description", "");
  r.finish();
  if (spec.vertices <= 0) r.fail("vertices", "must be > 0, got " + std::to_string(spec.vertices));
  if (spec.samples <= 0) r.fail("samples", "must be > 0, got " + std::to_string(spec.samples));
  return spec;
}

class ExternalMethod : public Method {
 public:
  ExternalMethod(std::string name, std::string dir, const EvalSpace& space,
                 const std::vector<TestSequence>& seqs, int64_t tolerance, const MetricOptions& metrics)
      : name_(std::move(name)), dir_(std::move(dir)), space_(space), tolerance_(tolerance) {
    if (!fs::is_directory(dir_))
      throw DataError("method " + quote(name_) + ": " + quote(dir_) + " is not a folder");
    spec_ = read_method_yaml((fs::path(dir_) / "method.yaml").string());
    check_diversity_samples(spec_.samples, metrics, (fs::path(dir_) / "method.yaml").string());
    if (spec_.vertices != space.vertices && spec_.vertices != space.full_vertices)
      throw DataError((fs::path(dir_) / "method.yaml").string() +
                      ": vertices: " + std::to_string(spec_.vertices) +
                      " matches neither the evaluated vertices (" + std::to_string(space.vertices) +
                      ") nor the full mesh (" + std::to_string(space.full_vertices) + ")");
    std::set<std::string> expected, present;
    for (const auto& s : seqs) expected.insert(s.file_stem);
    for (const auto& e : fs::directory_iterator(dir_))
      if (e.is_regular_file() && e.path().extension() == ".npy") present.insert(e.path().stem().string());
    std::vector<std::string> missing, extra;
    for (const auto& s : expected)
      if (!present.count(s)) missing.push_back(s + ".npy");
    for (const auto& s : present)
      if (!expected.count(s)) extra.push_back(s + ".npy");
    if (!missing.empty() || !extra.empty()) {
      std::ostringstream m;
      m << "method " << quote(name_) << " (" << dir_ << "): the prediction files do not match the "
        << expected.size() << " test utterances:";
      if (!missing.empty()) {
        m << " missing " << missing.size() << ":";
        for (const auto& f : missing) m << " " << f;
      }
      if (!missing.empty() && !extra.empty()) m << ";";
      if (!extra.empty()) {
        m << " extra " << extra.size() << ":";
        for (const auto& f : extra) m << " " << f;
      }
      throw DataError(m.str());
    }
  }
  const std::string& name() const override { return name_; }
  bool deterministic() const override { return spec_.samples == 1; }
  int64_t samples(int64_t /*requested*/) const override { return spec_.samples; }
  std::string source() const override { return dir_; }

  torch::Tensor predict(const TestSequence& seq, int64_t /*k*/) override {
    const std::string file = (fs::path(dir_) / (seq.file_stem + ".npy")).string();
    torch::Tensor a = read_npy(file);
    if (a.scalar_type() != torch::kFloat32)
      throw DataError(file + ": dtype " + std::string(c10::toString(a.scalar_type())) + ", expected float32");
    const int64_t N = spec_.vertices, K = spec_.samples;
    const std::string got = c10::str(a.sizes());
    auto bad = [&](const std::string& why) {
      return DataError(file + ": shape " + got + " disagrees with method.yaml (vertices: " +
                       std::to_string(N) + ", samples: " + std::to_string(K) + "): " + why);
    };
    // Normalise to [K, T, N, 3].
    if (K == 1) {
      if (a.dim() == 2) {
        if (a.size(1) != 3 * N) throw bad("expected [T, " + std::to_string(3 * N) + "]");
        a = a.view({1, a.size(0), N, 3});
      } else if (a.dim() == 3) {
        if (a.size(1) != N || a.size(2) != 3) throw bad("expected [T, " + std::to_string(N) + ", 3]");
        a = a.unsqueeze(0);
      } else if (a.dim() == 4 && a.size(0) == 1 && a.size(2) == N && a.size(3) == 3) {
        // [1, T, N, 3]
      } else {
        throw bad("expected [T, N*3] or [T, N, 3]");
      }
    } else {
      if (a.dim() == 3) {
        if (a.size(0) != K || a.size(2) != 3 * N)
          throw bad("expected [" + std::to_string(K) + ", T, " + std::to_string(3 * N) + "]");
        a = a.view({K, a.size(1), N, 3});
      } else if (a.dim() == 4) {
        if (a.size(0) != K || a.size(2) != N || a.size(3) != 3)
          throw bad("expected [" + std::to_string(K) + ", T, " + std::to_string(N) + ", 3]");
      } else {
        throw bad("expected [K, T, N*3] or [K, T, N, 3]");
      }
    }
    if (!torch::isfinite(a).all().item<bool>()) {
      const int64_t bad_count = (~torch::isfinite(a)).sum().item<int64_t>();
      throw DataError(file + ": " + std::to_string(bad_count) + " non-finite value(s) (NaN or inf)");
    }
    const int64_t T = a.size(1);
    if (T < seq.frames - tolerance_)
      throw DataError(file + ": " + std::to_string(T) + " frames but the ground truth has " +
                      std::to_string(seq.frames) + " (tolerance " + std::to_string(tolerance_) + ")");
    if (N != space_.vertices) a = a.index_select(2, space_.vertex_map);
    if (spec_.kind == "positions") a = a - space_.delta_template(seq.subject).view({1, 1, -1, 3});
    return a.reshape({a.size(0), T, space_.dim()}).contiguous();
  }

 private:
  std::string name_, dir_;
  const EvalSpace& space_;
  int64_t tolerance_;
  ExternalSpec spec_;
};

}  // namespace methods_detail

std::vector<TestSequence> test_sequences(const PreparedCorpus& corpus, Split split) {
  std::vector<TestSequence> out;
  std::map<std::string, size_t> at;
  for (int64_t i : corpus.indices(split)) {
    const Sample& s = corpus.samples[static_cast<size_t>(i)];
    auto it = at.find(s.utterance);
    if (it == at.end()) {
      TestSequence t;
      t.id = s.utterance;
      t.file_stem = methods_detail::file_stem_of(s.utterance);
      t.subject = s.subject;
      t.subject_name = corpus.subjects.at(static_cast<size_t>(s.subject));
      t.text = s.text;
      at[s.utterance] = out.size();
      out.push_back(std::move(t));
      it = at.find(s.utterance);
    }
    TestSequence& t = out[it->second];
    t.chunks.push_back(i);
    t.frames += s.num_frames();
    t.phones.insert(t.phones.end(), s.phones.begin(), s.phones.end());
    t.durations.insert(t.durations.end(), s.durations.begin(), s.durations.end());
  }
  for (auto& t : out) {
    std::sort(t.chunks.begin(), t.chunks.end(), [&](int64_t a, int64_t b) {
      return corpus.samples[static_cast<size_t>(a)].chunk < corpus.samples[static_cast<size_t>(b)].chunk;
    });
    // Re-collect phones in chunk order (chunks are stored in order already; this keeps it so).
    t.phones.clear();
    t.durations.clear();
    for (int64_t i : t.chunks) {
      const Sample& s = corpus.samples[static_cast<size_t>(i)];
      t.phones.insert(t.phones.end(), s.phones.begin(), s.phones.end());
      t.durations.insert(t.durations.end(), s.durations.begin(), s.durations.end());
    }
    t.aligned_phones = t.phones;
    t.aligned_durations = t.durations;
  }
  return out;
}

void use_tts_durations(std::vector<TestSequence>& sequences, int fps) {
  G2pOptions o;
  o.fps = fps;
  for (auto& s : sequences) {
    try {
      const G2pResult r = text_to_phones(s.text, o);
      s.phones = r.phone_symbols();
      s.durations = r.frames;
    } catch (const std::exception& e) {
      throw DataError(s.id + ": cannot derive TTS durations from " + quote(s.text) + ": " + e.what());
    }
  }
}

torch::Tensor EvalSpace::ground_truth(const TestSequence& seq) const {
  std::vector<torch::Tensor> parts;
  for (int64_t i : seq.chunks) parts.push_back(corpus->samples[static_cast<size_t>(i)].motion());
  torch::Tensor m = torch::cat(parts, 0).to(torch::kFloat);
  if (corpus->motion_kind == "weights") m = rig->deltas(m);
  TORCH_CHECK(m.size(1) == dim(), seq.id, ": ground truth has ", m.size(1), " values per frame, expected ",
              dim());
  return m.contiguous();
}

torch::Tensor EvalSpace::measured_frames(const TestSequence& seq) const {
  bool any_mask = false;
  for (int64_t i : seq.chunks) any_mask = any_mask || corpus->samples[static_cast<size_t>(i)].valid.defined();
  if (!any_mask) return {};
  std::vector<torch::Tensor> parts;
  for (int64_t i : seq.chunks) {
    const Sample& s = corpus->samples[static_cast<size_t>(i)];
    parts.push_back(s.valid.defined() ? s.valid.to(torch::kBool)
                                      : torch::ones({s.num_frames()}, torch::kBool));
  }
  return torch::cat(parts, 0);
}

torch::Tensor EvalSpace::delta_template(int64_t subject) const {
  return templates.at(static_cast<size_t>(subject)).index_select(0, vertex_map).contiguous();
}

EvalSpace make_eval_space(std::shared_ptr<const PreparedCorpus> corpus,
                          std::shared_ptr<const BlendshapeRig> rig, const DataConfig& data,
                          const std::string& lip_region, const std::string& upper_region) {
  EvalSpace sp;
  sp.corpus = corpus;
  sp.rig = rig;
  sp.lip_region = lip_region;
  sp.upper_region = upper_region;
  sp.units = rig->units();
  sp.mm_per_unit = rig->mm_per_unit();
  int64_t D = 0;
  if (corpus->motion_kind == "weights") {
    D = 3 * rig->num_masked_vertices();
  } else {
    for (const Sample& s : corpus->samples)
      if (s.deltas.defined()) {
        D = s.deltas.size(1);
        break;
      }
  }
  if (D <= 0 || D % 3 != 0) throw DataError("evaluate: the corpus has no vertex motion to evaluate");
  sp.vertices = D / 3;
  const bool masked = sp.vertices == rig->num_masked_vertices();
  if (!masked && sp.vertices != rig->num_vertices())
    throw DataError("evaluate: the corpus has " + std::to_string(sp.vertices) +
                    " vertices per frame but the rig " + quote(data.rig) + " (data.rig) has " +
                    std::to_string(rig->num_vertices()) + " (" + std::to_string(rig->num_masked_vertices()) +
                    " masked); set data.rig to the corpus' rig");
  sp.full_vertices = rig->num_vertices();
  sp.vertex_map =
      masked ? rig->mask().to(torch::kInt64).contiguous() : torch::arange(sp.vertices, torch::kInt64);
  sp.regions.num_vertices = sp.vertices;
  for (const auto& [name, dst] :
       {std::make_pair(lip_region, &sp.regions.lips), std::make_pair(upper_region, &sp.regions.upper_face)}) {
    const torch::Tensor full = rig->region(name).to(torch::kInt64).contiguous();  // DataError when absent
    const std::vector<int64_t> list(full.data_ptr<int64_t>(), full.data_ptr<int64_t>() + full.numel());
    *dst = methods_detail::to_delta_indices(list, sp.vertex_map);
    if (dst->empty())
      throw DataError("evaluate: region " + quote(name) + " of rig " + quote(rig->name()) +
                      " has no animated (masked) vertex");
  }
  // Templates per subject.
  if (corpus->format == "meshes" || corpus->format == "vocaset") {
    const CorpusIndex index = index_corpus(data);
    for (const auto& subject : corpus->subjects) {
      const std::string file = corpus->format == "meshes" ? index.neutral : index.templates.at(subject);
      torch::Tensor t = corpus_detail::read_vertices(file).contiguous();
      if (t.size(0) != sp.full_vertices)
        throw DataError(file + ": template has " + std::to_string(t.size(0)) + " vertices, the rig " +
                        std::to_string(sp.full_vertices));
      sp.templates.push_back(t);
    }
  } else {
    for (size_t i = 0; i < corpus->subjects.size(); ++i)
      sp.templates.push_back(rig->neutral().to(torch::kFloat));
  }
  sp.lipsync = methods_detail::lipsync_regions(*rig, sp);
  return sp;
}

std::unique_ptr<Method> make_zero_method(const EvalSpace& space) {
  return std::make_unique<methods_detail::ZeroMethod>(space.dim());
}

std::unique_ptr<Method> make_phoneme_mean_method(const EvalSpace& space, bool stressed) {
  return std::make_unique<methods_detail::PhonemeMeanMethod>(space, stressed);
}

std::unique_ptr<Method> make_external_method(const std::string& name, const std::string& dir,
                                             const EvalSpace& space,
                                             const std::vector<TestSequence>& sequences,
                                             int64_t frame_tolerance, const MetricOptions& metrics) {
  return std::make_unique<methods_detail::ExternalMethod>(name, dir, space, sequences, frame_tolerance,
                                                          metrics);
}

GroundTruthWriter::GroundTruthWriter(const std::string& dir, const EvalSpace& space) : dir_(dir) {
  namespace fs = std::filesystem;
  fs::create_directories(fs::path(dir) / "templates");
  std::ostringstream y;
  y << "# Ground truth written by `phonemenet evaluate --export-gt`: what the evaluator compares against.\n"
    << "kind: deltas\nvertices: " << space.vertices << "\nsamples: 1\n";
  write_file_bytes((fs::path(dir) / "method.yaml").string(), y.str());
  for (size_t s = 0; s < space.corpus->subjects.size(); ++s)
    write_npy((fs::path(dir) / "templates" / (space.corpus->subjects[s] + ".npy")).string(),
              space.delta_template(static_cast<int64_t>(s)));
  nlohmann::json r;
  r["vertices"] = space.vertices;
  r["full_vertices"] = space.full_vertices;
  r["rig"] = space.rig->name();
  r["units"] = space.units;
  r["mm_per_unit"] = space.mm_per_unit;
  r["fps"] = space.corpus->fps;
  r["lip_region"] = space.lip_region;
  r["upper_face_region"] = space.upper_region;
  r["lips"] = space.regions.lips;
  r["upper_face"] = space.regions.upper_face;
  r["lip_inner_upper"] = space.lipsync.upper;
  r["lip_inner_lower"] = space.lipsync.lower;
  r["mouth_corner_left"] = space.lipsync.corner_left;
  r["mouth_corner_right"] = space.lipsync.corner_right;
  r["vertical_axis"] = space.lipsync.axis;
  r["vertical_up"] = space.lipsync.up;
  r["lipsync_source"] = space.lipsync.source;
  const torch::Tensor vm = space.vertex_map.contiguous();
  r["vertex_map"] = std::vector<int64_t>(vm.data_ptr<int64_t>(), vm.data_ptr<int64_t>() + vm.numel());
  r["note"] =
      "lips / upper_face index the `vertices` rows of every .npy ([T, vertices*3], x y z per vertex); "
      "vertex_map[i] is the full-mesh index of row vertex i; templates/<subject>.npy are [vertices, 3]; "
      "lip_inner_* / mouth_corner_* (same indexing) and vertical_axis (0 x, 1 y, 2 z; vertical_up its sign) "
      "are the lip-sync sets; alignments/<file>.json hold each utterance's phones and frame durations";
  write_file_bytes((fs::path(dir) / "regions.json").string(), r.dump() + "\n");
}

void GroundTruthWriter::write(const TestSequence& seq, const torch::Tensor& gt) {
  namespace fs = std::filesystem;
  write_npy((fs::path(dir_) / (seq.file_stem + ".npy")).string(), gt.to(torch::kFloat).contiguous());
  nlohmann::json a;
  a["id"] = seq.id;
  a["subject"] = seq.subject_name;
  a["frames"] = seq.frames;
  a["phones"] = seq.aligned_phones;
  a["durations"] = seq.aligned_durations;
  fs::create_directories(fs::path(dir_) / "alignments");
  write_file_bytes((fs::path(dir_) / "alignments" / (seq.file_stem + ".json")).string(), a.dump() + "\n");
}

TestData load_test_data(const DataConfig& data, const std::string& run_dir, const std::string& lip_region,
                        const std::string& upper_region) {
  auto rig = std::make_shared<const BlendshapeRig>(BlendshapeRig::load(data.rig));
  VertexLayout layout;
  if (data.format == "meshes") {
    layout.num_vertices = rig->num_vertices();
    layout.mask = rig->mask();
  }
  PrepareResult prepared = prepare_corpus(data, corpus_cache_path(data, run_dir), layout);
  TestData t;
  if (!prepared.rebuilt_because.empty())
    t.cache_warning =
        "the corpus cache failed its content check and was rebuilt: " + prepared.rebuilt_because;
  t.corpus = std::make_shared<const PreparedCorpus>(std::move(prepared.corpus));
  t.space = make_eval_space(t.corpus, rig, data, lip_region, upper_region);
  t.seqs = test_sequences(*t.corpus, Split::kTest);
  if (t.seqs.empty()) throw DataError("evaluate: the test split of " + quote(data.root) + " is empty");
  return t;
}

}  // namespace phonemenet
