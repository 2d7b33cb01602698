// Prepared-corpus cache: one file, a JSON header and contiguous little-endian arrays.
#include "datasets/cache.h"

#include <torch/torch.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <tuple>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/checked.h"
#include "phonemenet/core/errors.h"

namespace phonemenet {

namespace cache_detail {

namespace fs = std::filesystem;

constexpr char kMagic[8] = {'P', 'N', 'C', 'A', 'C', 'H', 'E', '\0'};
constexpr int64_t kSampleFields = 12;

/// Content checksum of a cache: FNV-1a 64 over the index arrays (in header order, without the
/// padding) and then the motion floats (given as consecutive pieces), as 16 hex digits.
std::string payload_checksum(const std::vector<std::pair<const void*, size_t>>& arrays,
                             const std::vector<std::pair<const void*, size_t>>& motion) {
  uint64_t h = fnv1a_64("phonemenet corpus cache payload");
  for (const auto& [p, n] : arrays) h = fnv1a_64(p, n, h);
  for (const auto& [p, n] : motion) h = fnv1a_64(p, n, h);
  return hex64(h);
}

void append_raw(std::string& out, const void* data, size_t n) {
  out.append(static_cast<const char*>(data), n);
  out.append((8 - out.size() % 8) % 8, '\0');
}

template <class T>
void put(std::string& out, T v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}

template <class T>
T get_at(const std::string& bytes, size_t off) {
  T v;
  std::memcpy(&v, bytes.data() + off, sizeof(T));
  return v;
}

std::string stat_line(const std::string& path) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  const auto mtime = fs::last_write_time(path, ec);
  std::ostringstream o;
  o << path << '\t' << (ec ? -1 : static_cast<int64_t>(size)) << '\t'
    << (ec ? 0 : static_cast<int64_t>(mtime.time_since_epoch().count())) << '\n';
  return o.str();
}

/// Files a rig spec reads: every regular file under a rig folder (recursively, sorted), the manifest
/// file and its folder's files for a .yaml spec; none for "procedural".
std::vector<std::string> rig_files(const std::string& rig) {
  std::vector<std::string> out;
  std::error_code ec;
  if (rig.empty() || rig == "procedural") return out;
  fs::path dir(rig);
  if (!fs::is_directory(dir, ec)) {
    if (fs::exists(dir, ec)) out.push_back(dir.string());
    dir = dir.parent_path();
    if (dir.empty() || !fs::is_directory(dir, ec)) return out;
    for (const auto& e : fs::directory_iterator(dir, ec))
      if (e.is_regular_file(ec)) out.push_back(e.path().string());
  } else {
    for (const auto& e : fs::recursive_directory_iterator(dir, ec))
      if (e.is_regular_file(ec)) out.push_back(e.path().string());
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

}  // namespace cache_detail

std::string corpus_fingerprint(const DataConfig& d, const CorpusIndex& index) {
  std::ostringstream o;
  o << "version " << kCorpusCacheVersion << "\nroot " << d.root << "\nformat " << d.format << "\nfps "
    << d.fps << "\nmax_frames " << d.max_frames << "\nsplit_ratios";
  for (double r : d.split_ratios) o << ' ' << r;
  o << "\nsplit_seed " << d.split_seed << "\nsplit_file " << d.split_file << "\nskip_invalid "
    << d.skip_invalid << "\nframe_tolerance " << d.frame_tolerance << "\nsource_fps " << d.source_fps
    << "\ntimecode_fps " << d.timecode_fps << "\nswap_jaw_mouth_lr " << d.swap_jaw_mouth_lr << "\nsubjects";
  for (const auto& s : d.subjects) o << ' ' << s;
  o << "\nstrict " << d.strict << "\nweight_tolerance " << d.weight_tolerance << "\nmax_gap_frames "
    << d.max_gap_frames << "\ngap_policy " << d.gap_policy << "\nresolved_timecode_fps " << index.timecode_fps
    << "\nalignments " << d.alignments << "\nalign_max_cost " << d.align_max_cost;
  if (d.format == "meshes") o << "\nrig " << d.rig;
  o << "\nresolved_split_file " << index.split_file << "\n";
  std::string text = o.str();
  if (!index.split_file.empty()) text += cache_detail::stat_line(index.split_file);
  // The rig's files (mesh corpora are masked by it): a changed rig folder invalidates the cache.
  if (d.format == "meshes")
    for (const auto& f : cache_detail::rig_files(d.rig)) text += cache_detail::stat_line(f);
  uint64_t h = fnv1a_64(text);
  for (const auto& f : index.source_files) h = fnv1a_64(cache_detail::stat_line(f), h);
  h = fnv1a_64(std::to_string(index.source_files.size()), h);
  return hex64(h);
}

std::string encode_corpus_cache(const PreparedCorpus& c, const std::string& fingerprint) {
  using nlohmann::json;
  const int64_t n = static_cast<int64_t>(c.samples.size());
  TORCH_CHECK(c.splits.size() == c.samples.size(), "encode_corpus_cache: one split per sample");
  int64_t dim = -1, total_frames = 0, total_phones = 0, total_words = 0;
  std::map<std::string, int32_t> phone_index;
  std::vector<std::string> phone_table;
  std::vector<std::string> strings;
  std::map<std::string, int64_t> string_index;
  auto intern = [&](const std::string& s) {
    auto [it, fresh] = string_index.emplace(s, static_cast<int64_t>(strings.size()));
    if (fresh) strings.push_back(s);
    return it->second;
  };
  for (const auto& s : c.samples) {
    const torch::Tensor& m = s.motion();
    TORCH_CHECK(m.defined() && m.dim() == 2, "encode_corpus_cache: sample ", s.utterance, " has no motion");
    if (dim < 0) dim = m.size(1);
    TORCH_CHECK(m.size(1) == dim, "encode_corpus_cache: motion width differs between samples");
    total_frames += m.size(0);
    total_phones += static_cast<int64_t>(s.phones.size());
    total_words += static_cast<int64_t>(s.words.size());
  }
  std::vector<int64_t> samples(static_cast<size_t>(n * cache_detail::kSampleFields));
  std::vector<int32_t> phones;
  std::vector<int64_t> durations, words;
  phones.reserve(total_phones);
  durations.reserve(total_phones);
  words.reserve(total_words * 3);
  int64_t frame_off = 0;
  for (int64_t i = 0; i < n; ++i) {
    const Sample& s = c.samples[i];
    TORCH_CHECK(s.durations.size() == s.phones.size(), "encode_corpus_cache: phones/durations mismatch");
    int64_t* r = &samples[static_cast<size_t>(i * cache_detail::kSampleFields)];
    r[0] = s.subject;
    r[1] = s.chunk;
    r[2] = static_cast<int64_t>(c.splits[i]);
    r[3] = s.phones_from_words ? 1 : 0;
    r[4] = frame_off;
    r[5] = s.num_frames();
    r[6] = static_cast<int64_t>(phones.size());
    r[7] = static_cast<int64_t>(s.phones.size());
    r[8] = static_cast<int64_t>(words.size() / 3);
    r[9] = static_cast<int64_t>(s.words.size());
    r[10] = intern(s.utterance);
    r[11] = intern(s.text);
    frame_off += s.num_frames();
    for (size_t k = 0; k < s.phones.size(); ++k) {
      auto [it, fresh] = phone_index.emplace(s.phones[k], static_cast<int32_t>(phone_table.size()));
      if (fresh) phone_table.push_back(s.phones[k]);
      phones.push_back(it->second);
      durations.push_back(s.durations[k]);
    }
    for (const auto& w : s.words) {
      words.push_back(intern(w.text));
      words.push_back(w.start);
      words.push_back(w.end);
    }
  }
  std::vector<uint64_t> str_off{0};
  std::string str_bytes;
  for (const auto& s : strings) {
    str_bytes += s;
    str_off.push_back(str_bytes.size());
  }
  // Arrays are laid out after the header; offsets are relative to the start of the array area.
  struct Arr {
    const char* name;
    const void* data;
    size_t bytes;
    int64_t count;
  };
  std::vector<Arr> arrays = {
      {"samples", samples.data(), samples.size() * 8, n},
      {"phones", phones.data(), phones.size() * 4, static_cast<int64_t>(phones.size())},
      {"durations", durations.data(), durations.size() * 8, static_cast<int64_t>(durations.size())},
      {"words", words.data(), words.size() * 8, static_cast<int64_t>(words.size() / 3)},
      {"string_offsets", str_off.data(), str_off.size() * 8, static_cast<int64_t>(str_off.size())},
      {"string_bytes", str_bytes.data(), str_bytes.size(), static_cast<int64_t>(str_bytes.size())},
  };
  // The motion of every sample, in order (what follows the arrays in the file): views when the
  // samples already hold contiguous float32, so the checksum costs no copy.
  std::vector<torch::Tensor> motion_parts;
  std::vector<std::pair<const void*, size_t>> motion_spans, spans;
  for (const auto& s : c.samples) {
    motion_parts.push_back(s.motion().to(torch::kFloat).contiguous());
    motion_spans.emplace_back(motion_parts.back().data_ptr(), motion_parts.back().nbytes());
  }
  for (const auto& a : arrays) spans.emplace_back(a.data, a.bytes);
  json header;
  header["version"] = kCorpusCacheVersion;
  header["fingerprint"] = fingerprint;
  header["content_checksum"] = cache_detail::payload_checksum(spans, motion_spans);
  header["format"] = c.format;
  header["motion_kind"] = c.motion_kind;
  header["fps"] = c.fps;
  header["dim"] = dim;
  header["frames"] = total_frames;
  header["subjects"] = c.subjects;
  header["phone_table"] = phone_table;
  header["utterances"] = c.utterances;
  header["source_frames"] = c.source_frames;
  header["phones_from_words"] = c.phones_from_words;
  json skipped = json::array();
  for (const auto& p : c.skipped) skipped.push_back({p.file, p.reason});
  header["skipped"] = skipped;
  json psw = json::array();
  for (const auto& w : c.phone_split_words) psw.push_back({w.utterance, w.word, w.frames});
  header["phone_split_words"] = psw;
  header["repairs"] = c.repairs;
  header["alignments"] = c.alignments;
  json masked = json::array();  // [sample, start, length] runs of invalid frames
  for (int64_t i = 0; i < n; ++i) {
    const torch::Tensor& v = c.samples[static_cast<size_t>(i)].valid;
    if (!v.defined()) continue;
    const torch::Tensor b = v.to(torch::kBool).contiguous();
    const bool* p = b.data_ptr<bool>();
    for (int64_t t = 0; t < b.numel();) {
      if (p[t]) {
        ++t;
        continue;
      }
      int64_t e = t;
      while (e < b.numel() && !p[e]) ++e;
      masked.push_back({i, t, e - t});
      t = e;
    }
  }
  header["masked"] = masked;
  json arr = json::object();
  size_t off = 0;
  for (const auto& a : arrays) {
    arr[a.name] = {{"offset", off}, {"bytes", a.bytes}, {"count", a.count}};
    off += a.bytes + (8 - a.bytes % 8) % 8;
  }
  const size_t motion_bytes =
      static_cast<size_t>(std::max<int64_t>(total_frames, 0) * std::max<int64_t>(dim, 0)) * 4;
  arr["motion"] = {{"offset", off}, {"bytes", motion_bytes}, {"count", total_frames}};
  header["arrays"] = arr;
  std::string htext = header.dump();
  htext.append((8 - htext.size() % 8) % 8, ' ');
  std::string out;
  out.reserve(24 + htext.size() + off + motion_bytes);
  out.append(cache_detail::kMagic, 8);
  cache_detail::put<uint32_t>(out, kCorpusCacheVersion);
  cache_detail::put<uint32_t>(out, 0);
  cache_detail::put<uint64_t>(out, htext.size());
  out += htext;
  for (const auto& a : arrays) cache_detail::append_raw(out, a.data, a.bytes);
  for (const auto& [p, n] : motion_spans) out.append(static_cast<const char*>(p), n);
  return out;
}

namespace cache_detail {

/// Decodes a cache. `bytes` may stop where the motion array starts when `motion` is given (the
/// path reader reads the motion straight into its tensor).
PreparedCorpus parse(const std::string& bytes, const std::string& name, std::string* fingerprint,
                     torch::Tensor* motion_in) {
  using nlohmann::json;
  if (bytes.size() < 24 || std::memcmp(bytes.data(), cache_detail::kMagic, 8) != 0)
    throw FormatError::at_offset(name, 0, "not a phonemenet corpus cache (bad magic)");
  const uint32_t version = cache_detail::get_at<uint32_t>(bytes, 8);
  if (version != kCorpusCacheVersion)
    throw FormatError::at_offset(
        name, 8,
        "cache version " + std::to_string(version) + ", expected " + std::to_string(kCorpusCacheVersion));
  const uint64_t hlen = cache_detail::get_at<uint64_t>(bytes, 16);
  if (hlen > bytes.size() - 24) throw FormatError::at_offset(name, 16, "header length exceeds the file");
  json h;
  try {
    h = json::parse(bytes.begin() + 24, bytes.begin() + 24 + static_cast<std::ptrdiff_t>(hlen));
  } catch (const json::exception& e) {
    throw FormatError::at_offset(name, 24, std::string("bad header JSON: ") + e.what());
  }
  const size_t base = 24 + hlen;
  PreparedCorpus c;
  try {
    if (fingerprint) *fingerprint = h.at("fingerprint").get<std::string>();
    c.format = h.at("format").get<std::string>();
    c.motion_kind = h.at("motion_kind").get<std::string>();
    c.fps = h.at("fps").get<int>();
    c.subjects = h.at("subjects").get<std::vector<std::string>>();
    c.utterances = h.at("utterances").get<int64_t>();
    c.source_frames = h.at("source_frames").get<int64_t>();
    c.phones_from_words = h.at("phones_from_words").get<int64_t>();
    for (const auto& p : h.at("skipped"))
      c.skipped.push_back({p.at(0).get<std::string>(), p.at(1).get<std::string>()});
    for (const auto& w : h.at("phone_split_words"))
      c.phone_split_words.push_back(
          {w.at(0).get<std::string>(), w.at(1).get<std::string>(), w.at(2).get<int64_t>()});
    c.repairs = h.at("repairs");
    c.alignments = h.value("alignments", nlohmann::json::object());
  } catch (const json::exception& e) {
    throw FormatError::at_offset(name, 24, std::string("bad header: ") + e.what());
  }
  std::vector<std::string> phone_table;
  int64_t dim = 0, total_frames = 0;
  try {
    phone_table = h.at("phone_table").get<std::vector<std::string>>();
    dim = h.at("dim").get<int64_t>();
    total_frames = h.at("frames").get<int64_t>();
    for (const char* key :
         {"samples", "phones", "durations", "words", "string_offsets", "string_bytes", "motion"}) {
      (void)h.at("arrays").at(key).at("offset").get<size_t>();
      (void)h.at("arrays").at(key).at("bytes").get<size_t>();
    }
  } catch (const json::exception& e) {
    throw FormatError::at_offset(name, 24, std::string("bad header: ") + e.what());
  }
  if (dim < 0 || total_frames < 0)
    throw FormatError::at_offset(name, 24, "bad header: negative dim or frames");
  auto array = [&](const char* key, size_t elem) -> std::pair<const char*, int64_t> {
    const json& a = h.at("arrays").at(key);
    const size_t off = a.at("offset").get<size_t>(), nbytes = a.at("bytes").get<size_t>();
    size_t start = 0, end = 0;  // checked: an offset near 2^64 must not wrap back into the file
    if (!checked_add(base, off, &start) || !checked_add(start, nbytes, &end) || end > bytes.size())
      throw FormatError::at_offset(
          name, static_cast<int64_t>(start > 0 ? std::min<size_t>(start, INT64_MAX) : base),
          std::string("array '") + key + "' runs past the end of the file (truncated?)");
    if (elem > 1 && nbytes % elem != 0)
      throw FormatError::at_offset(name, static_cast<int64_t>(base + off),
                                   std::string("array '") + key + "' size");
    return {bytes.data() + base + off, static_cast<int64_t>(nbytes / elem)};
  };
  const auto [sp, sn] = array("samples", 8);
  const auto [pp, pn] = array("phones", 4);
  const auto [dp, dn] = array("durations", 8);
  const auto [wp, wn] = array("words", 8);
  const auto [op, on] = array("string_offsets", 8);
  const auto [bp, bn] = array("string_bytes", 1);
  const char* mp = nullptr;
  int64_t mn = 0;
  if (motion_in) {
    mn = motion_in->numel();
  } else {
    std::tie(mp, mn) = array("motion", 4);
  }
  int64_t motion_values = 0;  // checked: frames × dim must not wrap to the array's size
  if (sn % cache_detail::kSampleFields != 0 || pn != dn || wn % 3 != 0 || on < 1 ||
      !checked_mul(total_frames, dim, &motion_values) || mn != motion_values)
    throw FormatError::at_offset(name, static_cast<int64_t>(base), "inconsistent array sizes");
  std::vector<int64_t> samples(sn), durations(dn), words(wn);
  std::vector<int32_t> phones(pn);
  std::vector<uint64_t> str_off(on);
  std::memcpy(samples.data(), sp, sn * 8);
  std::memcpy(phones.data(), pp, pn * 4);
  std::memcpy(durations.data(), dp, dn * 8);
  std::memcpy(words.data(), wp, wn * 8);
  std::memcpy(str_off.data(), op, on * 8);
  auto str = [&](int64_t k) {
    if (k < 0 || k >= on - 1 || str_off[k + 1] > static_cast<uint64_t>(bn) || str_off[k] > str_off[k + 1])
      throw FormatError::at_offset(name, static_cast<int64_t>(base), "bad string index " + std::to_string(k));
    return std::string(bp + str_off[k], bp + str_off[k + 1]);
  };
  // One tensor owns all motion; samples are views into it.
  torch::Tensor motion;
  if (motion_in) {
    motion = *motion_in;
  } else {
    motion = torch::empty({total_frames, std::max<int64_t>(dim, 0)}, torch::kFloat);
    if (mn > 0) std::memcpy(motion.data_ptr<float>(), mp, static_cast<size_t>(mn) * 4);
  }
  // Content: the checksum of the arrays and the motion, then finite motion. A cache edited or
  // corrupted after it was written is an error, never "up to date".
  {
    const std::string stored = h.value("content_checksum", std::string());
    const std::string computed = cache_detail::payload_checksum({{sp, static_cast<size_t>(sn) * 8},
                                                                 {pp, static_cast<size_t>(pn) * 4},
                                                                 {dp, static_cast<size_t>(dn) * 8},
                                                                 {wp, static_cast<size_t>(wn) * 8},
                                                                 {op, static_cast<size_t>(on) * 8},
                                                                 {bp, static_cast<size_t>(bn)}},
                                                                {{motion.data_ptr(), motion.nbytes()}});
    if (stored != computed)
      throw FormatError::at_offset(name, static_cast<int64_t>(base),
                                   "content checksum mismatch (stored " + quote(stored) + ", computed " +
                                       quote(computed) +
                                       "): the cache was modified or corrupted; delete it to rebuild it");
    const int64_t finite = motion.numel() == 0 ? 0 : torch::isfinite(motion).sum().item<int64_t>();
    if (finite != motion.numel())
      throw FormatError::at_offset(name, static_cast<int64_t>(base),
                                   std::to_string(motion.numel() - finite) +
                                       " non-finite motion value(s); delete the cache to rebuild it");
  }
  const int64_t n = sn / cache_detail::kSampleFields;
  c.samples.resize(n);
  c.splits.resize(n);
  for (int64_t i = 0; i < n; ++i) {
    const int64_t* r = &samples[i * cache_detail::kSampleFields];
    Sample& s = c.samples[i];
    // [start, start + length) inside [0, size), without the sum (values from the file can overflow it).
    auto within = [](int64_t start, int64_t length, int64_t size) {
      return start >= 0 && length >= 0 && start <= size && length <= size - start;
    };
    const bool ok = r[0] >= 0 && r[0] < static_cast<int64_t>(c.subjects.size()) && r[2] >= 0 && r[2] <= 2 &&
                    within(r[4], r[5], total_frames) && within(r[6], r[7], pn) && within(r[8], r[9], wn / 3);
    if (!ok)
      throw FormatError::at_offset(name, static_cast<int64_t>(base),
                                   "bad sample record " + std::to_string(i));
    s.subject = r[0];
    s.chunk = r[1];
    c.splits[i] = static_cast<Split>(r[2]);
    s.phones_from_words = r[3] != 0;
    s.fps = c.fps;
    s.utterance = str(r[10]);
    s.text = str(r[11]);
    for (int64_t k = r[6]; k < r[6] + r[7]; ++k) {
      if (phones[k] < 0 || phones[k] >= static_cast<int32_t>(phone_table.size()))
        throw FormatError::at_offset(name, static_cast<int64_t>(base), "bad phone index");
      s.phones.push_back(phone_table[phones[k]]);
      s.durations.push_back(durations[k]);
    }
    for (int64_t k = r[8]; k < r[8] + r[9]; ++k)
      s.words.push_back({str(words[k * 3]), words[k * 3 + 1], words[k * 3 + 2]});
    torch::Tensor m = motion.narrow(0, r[4], r[5]);
    if (c.motion_kind == "weights")
      s.weights = m;
    else
      s.deltas = m;
  }
  try {
    for (const auto& m : h.at("masked")) {
      const int64_t i = m.at(0).get<int64_t>(), t = m.at(1).get<int64_t>(), len = m.at(2).get<int64_t>();
      if (i < 0 || i >= n || t < 0 || len < 1 || t > c.samples[static_cast<size_t>(i)].num_frames() ||
          len > c.samples[static_cast<size_t>(i)].num_frames() - t)
        throw FormatError::at_offset(name, 24, "bad masked run " + m.dump());
      Sample& s = c.samples[static_cast<size_t>(i)];
      if (!s.valid.defined()) s.valid = torch::ones({s.num_frames()}, torch::kBool);
      s.valid.narrow(0, t, len).fill_(false);
    }
  } catch (const nlohmann::json::exception& e) {
    throw FormatError::at_offset(name, 24, std::string("bad header: ") + e.what());
  }
  return c;
}

}  // namespace cache_detail

PreparedCorpus parse_corpus_cache(const std::string& bytes, const std::string& name,
                                  std::string* fingerprint) {
  return cache_detail::parse(bytes, name, fingerprint, nullptr);
}

void write_corpus_cache(const std::string& path, const PreparedCorpus& corpus,
                        const std::string& fingerprint) {
  namespace fs = std::filesystem;
  const std::string bytes = encode_corpus_cache(corpus, fingerprint);
  const fs::path p(path);
  std::error_code ec;
  if (p.has_parent_path()) fs::create_directories(p.parent_path(), ec);
  const std::string tmp = path + ".tmp";
  {
    errno = 0;
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw DataError(tmp + ": cannot write the corpus cache: " + std::strerror(errno));
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    out.flush();
    if (!out) {
      const std::string why = errno != 0 ? std::strerror(errno) : "unknown reason";
      out.close();
      fs::remove(tmp, ec);  // no partial cache left behind (ENOSPC)
      throw DataError(tmp + ": writing the corpus cache (" + std::to_string(bytes.size()) +
                      " bytes) failed: " + why);
    }
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    const std::string why = ec.message();
    fs::remove(tmp, ec);
    throw DataError(path + ": cannot move the cache into place: " + why);
  }
}

PreparedCorpus read_corpus_cache(const std::string& path, std::string* fingerprint) {
  // Header and index arrays into memory, motion straight into its tensor (one copy of the bulk).
  // Anything unexpected falls back to the byte parser, which names the problem.
  std::ifstream in(path, std::ios::binary);
  if (!in) throw DataError(path + ": cannot open the corpus cache");
  in.seekg(0, std::ios::end);
  const uint64_t size = static_cast<uint64_t>(in.tellg());
  in.seekg(0);
  if (size < 24) return parse_corpus_cache(read_file_bytes(path), path, fingerprint);
  std::string prefix(24, '\0');
  in.read(prefix.data(), 24);
  const uint64_t hlen = cache_detail::get_at<uint64_t>(prefix, 16);
  if (std::memcmp(prefix.data(), cache_detail::kMagic, 8) != 0 || hlen > size - 24)
    return parse_corpus_cache(read_file_bytes(path), path, fingerprint);
  prefix.resize(24 + hlen);
  in.read(prefix.data() + 24, static_cast<std::streamsize>(hlen));
  uint64_t moff = 0, mbytes = 0;
  int64_t frames = 0, dim = 0;
  try {
    const nlohmann::json h = nlohmann::json::parse(prefix.begin() + 24, prefix.end());
    moff = h.at("arrays").at("motion").at("offset").get<uint64_t>();
    mbytes = h.at("arrays").at("motion").at("bytes").get<uint64_t>();
    frames = h.at("frames").get<int64_t>();
    dim = h.at("dim").get<int64_t>();
  } catch (const nlohmann::json::exception&) {
    return parse_corpus_cache(read_file_bytes(path), path, fingerprint);
  }
  const uint64_t base = 24 + hlen;
  frames = std::max<int64_t>(frames, 0);
  dim = std::max<int64_t>(dim, 0);
  if (base + moff + mbytes > size || mbytes != static_cast<uint64_t>(frames * dim) * 4)
    return parse_corpus_cache(read_file_bytes(path), path, fingerprint);
  prefix.resize(base + moff);
  in.read(prefix.data() + base, static_cast<std::streamsize>(moff));
  torch::Tensor motion = torch::empty({frames, dim}, torch::kFloat);
  in.read(reinterpret_cast<char*>(motion.data_ptr<float>()), static_cast<std::streamsize>(mbytes));
  if (!in) throw DataError(path + ": cannot read the corpus cache");
  return cache_detail::parse(prefix, path, fingerprint, &motion);
}

std::string read_corpus_cache_fingerprint(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return "";
  char head[24];
  if (!in.read(head, 24) || std::memcmp(head, cache_detail::kMagic, 8) != 0) return "";
  uint32_t version;
  uint64_t hlen;
  std::memcpy(&version, head + 8, 4);
  std::memcpy(&hlen, head + 16, 8);
  if (version != kCorpusCacheVersion || hlen > (1u << 30)) return "";
  std::string h(hlen, '\0');
  if (!in.read(h.data(), static_cast<std::streamsize>(hlen))) return "";
  try {
    return nlohmann::json::parse(h).at("fingerprint").get<std::string>();
  } catch (const nlohmann::json::exception&) {
    return "";
  }
}

std::string corpus_cache_path(const DataConfig& data, const std::string& run_dir) {
  const std::filesystem::path dir = data.cache_dir.empty() ? std::filesystem::path(run_dir) / "cache"
                                                           : std::filesystem::path(data.cache_dir);
  return (dir / "corpus.pncache").string();
}

PrepareResult prepare_corpus(const DataConfig& data, const std::string& cache_path,
                             const VertexLayout& layout) {
  PrepareResult r;
  r.cache_path = cache_path;
  const CorpusIndex index = index_corpus(data);
  const std::string fp = corpus_fingerprint(data, index);
  if (read_corpus_cache_fingerprint(cache_path) == fp) {
    try {
      std::string stored;
      r.corpus = read_corpus_cache(cache_path, &stored);
      r.from_cache = true;
      return r;
    } catch (const Error& e) {       // FormatError (content) or DataError (unreadable)
      r.rebuilt_because = e.what();  // a damaged cache is rebuilt from the corpus, and said so
    }
  }
  DataConfig d = data;
  if (d.alignment_dir.empty())  // derived TextGrids beside the cache, for the user to read (or fix)
    d.alignment_dir = (std::filesystem::path(cache_path).parent_path() / "alignments").string();
  r.corpus = build_corpus(d, layout);
  write_corpus_cache(cache_path, r.corpus, fp);
  return r;
}

}  // namespace phonemenet
