// Loading: one utterance (motion + alignment, capture repairs) and the whole prepared corpus.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <set>
#include <sstream>

#include "datasets/corpus.h"
#include "datasets/corpus_audio.h"
#include "datasets/corpus_files.h"
#include "datasets/rig.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/beat_json.h"
#include "phonemenet/formats/llf_csv.h"
#include "phonemenet/formats/textgrid.h"
#include "phonemenet/text/align.h"

namespace phonemenet {

namespace corpus_load_detail {

// data.alignments: auto. The transcript (the bytes of files.transcript) aligned to the take's audio
// (text/align.h), as a TextGrid in
// MFA's layout, written to `tg_file` (when given, complete or not at all); `report` gets {utterance,
// audio, textgrid, cost, voices, seconds}.
TextGrid derive_alignment(const UtteranceFiles& files, const std::string& transcript_bytes,
                          const std::string& audio, const DataConfig& data, const std::string& tg_file,
                          nlohmann::json& report) {
  const std::string text = text_as_utf8(transcript_bytes, files.transcript);
  if (trim(text).empty()) throw DataError(files.transcript + ": the transcript is empty");
  const SpeechAudio speech = load_speech(audio, kSpeechSampleRate, /*normalize=*/false);
  AlignOptions o;
  o.max_cost = data.align_max_cost;
  const ForcedAlignment a = align_transcript(speech.samples, text, o, audio);
  TextGrid tg = timing_textgrid(a.timing);
  if (!tg_file.empty()) {
    std::filesystem::create_directories(std::filesystem::path(tg_file).parent_path());
    write_file_atomic(tg_file, encode_textgrid(tg));
  }
  report = {{"utterance", files.id}, {"audio", audio},     {"textgrid", tg_file},
            {"cost", a.cost},        {"voices", a.voices}, {"seconds", a.timing.total_seconds}};
  return tg;
}

/// Validity at `fps` of a source validity sampled uniformly at `src_fps`: frame t (time t / fps) is
/// valid when the source samples it interpolates between are.
std::vector<bool> resample_validity(const std::vector<bool>& valid, double src_fps, int64_t frames, int fps) {
  std::vector<bool> out(static_cast<size_t>(std::max<int64_t>(frames, 0)), true);
  const int64_t n = static_cast<int64_t>(valid.size());
  for (int64_t t = 0; t < frames; ++t) {
    const double x = static_cast<double>(t) * src_fps / fps;
    const int64_t j = std::min<int64_t>(static_cast<int64_t>(std::floor(x + 1e-9)), n - 1);
    const bool exact = x - static_cast<double>(j) <= 1e-9 || j + 1 >= n;
    out[static_cast<size_t>(t)] =
        valid[static_cast<size_t>(j)] && (exact || valid[static_cast<size_t>(j + 1)]);
  }
  return out;
}

/// Maximal runs [begin, end) of `flag == want`.
std::vector<std::pair<int64_t, int64_t>> runs(const std::vector<bool>& flag, bool want) {
  std::vector<std::pair<int64_t, int64_t>> out;
  const int64_t n = static_cast<int64_t>(flag.size());
  for (int64_t t = 0; t < n;) {
    if (flag[static_cast<size_t>(t)] != want) {
      ++t;
      continue;
    }
    int64_t e = t;
    while (e < n && flag[static_cast<size_t>(e)] == want) ++e;
    out.push_back({t, e});
    t = e;
  }
  return out;
}

/// Cuts a take with long gaps (invalid frames) into the segments between them. Every invalid run must
/// lie outside all words, else DataError. Segments without a word are dropped (counted).
std::vector<Sample> split_at_gaps(const Sample& s, const std::vector<bool>& valid, const std::string& file,
                                  int64_t& silent_dropped) {
  for (const auto& [g0, g1] : runs(valid, false))
    for (const auto& w : s.words)
      if (w.start < g1 && w.end > g0) {
        char buf[64];
        std::snprintf(buf, sizeof(buf), "%.3f s", static_cast<double>(g0) / s.fps);
        throw DataError(
            file + ": a tracking gap of " + std::to_string(g1 - g0) + " frames at " + buf + " (frame " +
            std::to_string(g0) + ") lies inside the word " + quote(w.text) +
            ", so the take cannot be split there (raise data.max_gap_frames, set data.gap_policy: "
            "mask, or re-record the take)");
      }
  std::vector<Sample> parts;
  for (const auto& [b, e] : runs(valid, true)) {
    Sample part = slice_sample(s, b, e, 0);
    if (part.words.empty() && !s.words.empty()) {
      ++silent_dropped;
      continue;
    }
    parts.push_back(std::move(part));
  }
  for (size_t k = 0; k < parts.size(); ++k) parts[k].utterance = s.utterance + "#" + std::to_string(k + 1);
  return parts;
}

}  // namespace corpus_load_detail

VertexLayout vertex_layout_for(const DataConfig& data) {
  VertexLayout layout;
  if (data.format == "meshes") {
    const BlendshapeRig rig = BlendshapeRig::load(data.rig);
    layout.num_vertices = rig.num_vertices();
    layout.mask = rig.mask();
  }
  return layout;
}

LlfReadOptions llf_read_options(const DataConfig& data, double timecode_fps) {
  LlfReadOptions o;
  o.timecode_fps = timecode_fps;
  o.swap_jaw_mouth_lr = data.swap_jaw_mouth_lr;
  o.strict = data.strict;
  o.weight_tolerance = data.weight_tolerance;
  o.max_gap_frames = data.max_gap_frames;
  o.mask_gaps = data.gap_policy == "mask";
  return o;
}

LoadedUtterance load_utterance(const CorpusIndex& index, const UtteranceFiles& files, const DataConfig& data,
                               const VertexLayout& layout) {
  namespace d = corpus_load_detail;
  Sample s;
  s.utterance = files.id;
  s.fps = data.fps;
  bool aligned = false;
  LoadedUtterance out;
  Alignment al;
  const std::string transcript = files.transcript.empty() ? "" : read_file_bytes(files.transcript);
  if (!files.textgrid.empty()) {
    al = alignment_from_textgrid(read_textgrid(files.textgrid), data.fps, files.textgrid);
    aligned = true;
  } else if (data.alignments == "auto" && !files.transcript.empty()) {
    const std::string audio = utterance_audio_file(index, files);
    if (audio.empty())
      throw DataError(files.motion + ": no TextGrid and no audio to align the transcript to");
    const std::string tg_file =
        data.alignment_dir.empty()
            ? ""
            : (std::filesystem::path(data.alignment_dir) / (files.id + ".TextGrid")).string();
    const TextGrid tg = d::derive_alignment(files, transcript, audio, data, tg_file, out.alignment);
    al = alignment_from_textgrid(tg, data.fps, tg_file.empty() ? audio : tg_file);
    aligned = true;
  }
  const bool derived = !out.alignment.is_null();
  // Transcript.
  const std::string words = normalize_transcript(corpus_detail::join_words(al.words));
  if (!files.transcript.empty()) {
    s.text = normalize_transcript(transcript);
    // A derived alignment's words are the transcript's as flite reads them ("3" → "three").
    if (aligned && !derived && !al.words.empty() && s.text != words)
      throw DataError(files.transcript + ": transcript " + quote(s.text) +
                      " disagrees with the TextGrid words " + quote(words) + " of " + files.textgrid);
  } else {
    s.text = words;
  }
  // Motion at the source rate.
  torch::Tensor values;     // [N, D]
  std::vector<bool> valid;  // N source validity flags (LLF takes with long gaps), else empty
  double src_fps = index.source_fps;
  bool is_weights = false;
  if (index.format == "arkit") {
    LlfTake take = read_llf_csv(files.motion, llf_read_options(data, index.timecode_fps));
    values = take.weights;
    src_fps = take.fps;  // uniform on the repaired time axis
    is_weights = true;
    if (take.repairs.invalid_frames > 0) valid = take.valid;
    if (!take.repairs.empty()) {
      out.repairs = llf_repairs_json(take.repairs, take.fps);
      out.repairs["utterance"] = files.id;
      out.repairs["file"] = files.motion;
      out.repairs["fps"] = take.fps;
    }
  } else if (index.format == "beat") {
    BeatTake take = read_beat_json(files.motion, src_fps);
    values = take.weights;
    src_fps = take.fps;
    is_weights = true;
  } else {
    if (!(src_fps > 0))
      throw DataError(files.motion + ": the source frame rate is unknown; set data.source_fps or fps in " +
                      (std::filesystem::path(index.root) / "corpus.yaml").string());
    const std::string tpl_file = index.format == "meshes" ? index.neutral : index.templates.at(files.subject);
    const torch::Tensor tpl = corpus_detail::read_vertices(tpl_file);
    const corpus_detail::VertexFrames vf =
        corpus_detail::read_vertex_frames(files.motion, data.max_gap_frames);
    const torch::Tensor& frames = vf.frames;
    if (!vf.missing.empty() || !vf.nonfinite.empty()) {
      auto list = [](const std::vector<int64_t>& v) {
        std::string t;
        for (size_t i = 0; i < v.size() && i < 8; ++i) t += (i ? ", " : "") + std::to_string(v[i]);
        return t + (v.size() > 8 ? ", ..." : "");
      };
      const std::string what =
          (vf.missing.empty()
               ? ""
               : std::to_string(vf.missing.size()) + " missing frame number(s) (" + list(vf.missing) + ")") +
          (vf.missing.empty() || vf.nonfinite.empty() ? "" : " and ") +
          (vf.nonfinite.empty()
               ? ""
               : std::to_string(vf.nonfinite.size()) + " frame(s) with NaN/Inf vertices (at positions " +
                     list(vf.nonfinite) + ")");
      if (data.strict) throw DataError(files.motion + ": " + what + " (data.strict: true refuses repairs)");
      if (vf.longest_gap > data.max_gap_frames)
        throw DataError(files.motion + ": " + what + ": a run of " + std::to_string(vf.longest_gap) +
                        " bad frames is longer than data.max_gap_frames = " +
                        std::to_string(data.max_gap_frames) + ", too long to interpolate");
      out.repairs["utterance"] = files.id;
      out.repairs["file"] = files.motion;
      out.repairs["dropped_frames"] = static_cast<int64_t>(vf.missing.size());
      out.repairs["nonfinite_frames"] = static_cast<int64_t>(vf.nonfinite.size());
      out.repairs["interpolated_frames"] = static_cast<int64_t>(vf.missing.size() + vf.nonfinite.size());
    }
    const int64_t V = tpl.size(0);
    if (frames.size(1) != V)
      throw DataError(files.motion + ": " + std::to_string(frames.size(1)) +
                      " vertices per frame but the template " + tpl_file + " has " + std::to_string(V));
    if (layout.num_vertices >= 0 && layout.num_vertices != V)
      throw DataError(files.motion + ": " + std::to_string(V) + " vertices but the rig (data.rig = " +
                      quote(data.rig) + ") has " + std::to_string(layout.num_vertices));
    torch::Tensor dl = frames - tpl.unsqueeze(0);
    if (layout.mask.defined()) dl = dl.index_select(1, layout.mask);
    values = dl.reshape({dl.size(0), -1});
  }
  const int64_t n = values.size(0);
  if (n == 0) throw DataError(files.motion + ": no frames");
  const int64_t t_motion = resampled_frame_count(n, src_fps, data.fps);
  int64_t T = t_motion;
  if (aligned) {
    T = al.num_frames();
    if (std::abs(t_motion - T) > data.frame_tolerance) {
      std::ostringstream m;
      m << files.motion << ": " << n << " frames at " << src_fps << " fps give " << t_motion << " frames at "
        << data.fps << " fps but the alignment "
        << (derived ? "derived from " + out.alignment.value("audio", std::string()) : files.textgrid)
        << " covers " << T << " (more than data.frame_tolerance = " << data.frame_tolerance << " apart)";
      throw DataError(m.str());
    }
    s.words = std::move(al.words);
    s.phones = std::move(al.phones);
    s.durations = std::move(al.durations);
    s.phones_from_words = al.phones_from_words;
  }
  if (T <= 0) throw DataError(files.motion + ": the utterance is shorter than one frame");
  torch::Tensor motion = resample_linear(values, src_fps, T, data.fps);
  if (is_weights)
    s.weights = motion;
  else
    s.deltas = motion;
  if (valid.empty()) {
    out.parts.push_back(std::move(s));
    return out;
  }
  // Long gaps: mask the frames, or split the take between words.
  const std::vector<bool> fv = d::resample_validity(valid, src_fps, T, data.fps);
  int64_t masked = 0;
  for (bool v : fv) masked += v ? 0 : 1;
  if (data.gap_policy == "mask") {
    if (masked > 0) {
      std::vector<uint8_t> flags(fv.begin(), fv.end());
      s.valid = torch::from_blob(flags.data(), {T}, torch::kUInt8).to(torch::kBool).clone();
    }
    out.repairs["masked_frames"] = masked;
    out.repairs["segments"] = 1;
    out.parts.push_back(std::move(s));
    return out;
  }
  int64_t silent = 0;
  out.parts = d::split_at_gaps(s, fv, files.motion, silent);
  if (out.parts.empty())
    throw DataError(files.motion + ": no tracked segment with a word is left after removing the long gaps");
  if (out.parts.size() == 1) out.parts[0].utterance = files.id;  // trimmed, not split
  out.repairs["segments"] = out.parts.size();
  out.repairs["dropped_frames_at_fps"] = masked;
  out.repairs["silent_segments_dropped"] = silent;
  return out;
}

std::vector<int64_t> PreparedCorpus::indices(Split split) const {
  std::vector<int64_t> out;
  for (size_t i = 0; i < splits.size(); ++i)
    if (splits[i] == split) out.push_back(static_cast<int64_t>(i));
  return out;
}

PreparedCorpus build_corpus(const DataConfig& data, const VertexLayout& layout) {
  const CorpusIndex idx = index_corpus(data);
  std::vector<CorpusProblem> problems = idx.problems;
  std::vector<Sample> full;
  std::vector<std::string> subject_of, id_of;  // per part: subject and the utterance id on disk
  std::vector<CorpusProblem> skipped = idx.skipped;
  std::vector<nlohmann::json> repairs;
  nlohmann::json derived = nlohmann::json::array();
  Progress progress("prepare", static_cast<int64_t>(idx.utterances.size()));
  for (const auto& u : idx.utterances) {
    try {
      LoadedUtterance lu = load_utterance(idx, u, data, layout);
      for (Sample& part : lu.parts) {
        full.push_back(std::move(part));
        subject_of.push_back(u.subject);
        id_of.push_back(u.id);
      }
      if (!lu.repairs.is_null()) repairs.push_back(std::move(lu.repairs));
      if (!lu.alignment.is_null()) derived.push_back(std::move(lu.alignment));
    } catch (const NoAudioStream& e) {
      // A take recorded without sound and aligned from it: skipped, counted.
      skipped.push_back(
          {u.audio.empty() ? u.motion : u.audio, "take " + u.id + " cannot be aligned: " + e.what()});
    } catch (const std::exception& e) {
      problems.push_back({u.motion, describe_exception(e)});
    }
    progress.advance();
  }
  progress.finish();
  PreparedCorpus pc;
  pc.format = data.format;
  pc.motion_kind = data.format == "arkit" || data.format == "beat" ? "weights" : "deltas";
  pc.fps = data.fps;
  if (!problems.empty() && !data.skip_invalid) {
    std::string m = std::to_string(problems.size()) + " bad utterance(s) or subject(s) in " + data.root +
                    " (set data.skip_invalid: true to skip them):";
    for (const auto& p : problems) m += "\n  " + p.file + ": " + p.reason;
    throw DataError(m);
  }
  pc.skipped = skipped;
  pc.skipped.insert(pc.skipped.end(), problems.begin(), problems.end());
  pc.alignments = {{"derived", derived.size()}, {"takes", derived}};
  pc.repairs = repairs_summary_json(repairs);
  if (full.empty()) throw DataError(data.root + ": no valid utterances");
  std::set<std::string> subj(subject_of.begin(), subject_of.end());
  pc.subjects.assign(subj.begin(), subj.end());
  // Splits per utterance.
  std::vector<Split> utt_split(full.size());
  const std::string split_file = idx.split_file;
  if (!split_file.empty()) {
    const auto table = read_split_file(split_file);
    std::map<std::string, Split> norm;
    for (const auto& [k, v] : table) norm.emplace(normalize_transcript(k), v);
    std::vector<std::string> missing;
    for (size_t i = 0; i < full.size(); ++i) {
      const std::string& id = id_of[i];
      const std::string stem = id.substr(id.find('/') + 1);
      const std::string key = corpus_detail::sentence_key(full[i]);
      auto it = table.find(id);
      if (it == table.end()) it = table.find(stem);
      if (it == table.end()) it = table.find(key);
      if (it == table.end()) {
        auto jt = norm.find(full[i].text);
        if (jt == norm.end() || full[i].text.empty()) {
          missing.push_back(id);
          continue;
        }
        utt_split[i] = jt->second;
      } else {
        utt_split[i] = it->second;
      }
    }
    if (!missing.empty()) {
      std::string m = split_file + ": " + std::to_string(missing.size()) + " utterance(s) not listed:";
      for (const auto& id : missing) m += " " + quote(id);
      throw DataError(m);
    }
    std::map<std::string, std::pair<Split, std::string>> seen;
    for (size_t i = 0; i < full.size(); ++i) {
      const std::string key = corpus_detail::sentence_key(full[i]);
      auto [it, fresh] = seen.emplace(key, std::make_pair(utt_split[i], full[i].utterance));
      if (!fresh && it->second.first != utt_split[i])
        throw DataError(split_file + ": sentence " + quote(key) + " is in " + split_name(it->second.first) +
                        " (" + it->second.second + ") and in " + split_name(utt_split[i]) + " (" +
                        full[i].utterance + "); splits must be disjoint in sentences");
    }
  } else {
    std::vector<std::string> keys;
    for (const auto& s : full) keys.push_back(corpus_detail::sentence_key(s));
    const auto table = assign_splits(keys, data.split_ratios, data.split_seed);
    for (size_t i = 0; i < full.size(); ++i) utt_split[i] = table.at(keys[i]);
  }
  for (size_t i = 0; i < full.size(); ++i) {
    Sample& s = full[i];
    s.subject = std::lower_bound(pc.subjects.begin(), pc.subjects.end(), subject_of[i]) - pc.subjects.begin();
    pc.source_frames += s.num_frames();
    pc.phones_from_words += s.phones_from_words ? 1 : 0;
    for (Sample& c : chunk_sample(s, data.max_frames, &pc.phone_split_words)) {
      pc.samples.push_back(std::move(c));
      pc.splits.push_back(utt_split[i]);
    }
  }
  pc.utterances = static_cast<int64_t>(full.size());
  return pc;
}

}  // namespace phonemenet
