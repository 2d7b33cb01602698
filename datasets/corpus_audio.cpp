// The speech of every corpus chunk (see corpus_audio.h).
#include "datasets/corpus_audio.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <set>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/audio_input.h"

namespace phonemenet {

std::string utterance_audio_file(const CorpusIndex& index, const UtteranceFiles& u) {
  namespace fs = std::filesystem;
  if (!u.audio.empty()) return u.audio;  // the layout named it (a Live Link Face take's .mov)
  std::vector<fs::path> candidates;
  if (index.format == "vocaset") {
    const fs::path stem = fs::path(u.motion).stem();
    candidates = {fs::path(index.root) / "wav" / (stem.string() + ".wav"),
                  fs::path(index.root) / "wav" / (stem.string() + ".flac")};
  }
  const bool folder = fs::is_directory(u.motion);  // meshes: <utt>/ frames → <utt>.wav beside it
  for (const char* ext : {".wav", ".flac"})
    candidates.push_back(folder ? fs::path(u.motion + ext) : fs::path(u.motion).replace_extension(ext));
  for (const auto& c : candidates)
    if (fs::is_regular_file(c)) return c.string();
  return "";
}

std::vector<int64_t> chunk_start_frames(const PreparedCorpus& corpus) {
  std::vector<int64_t> starts(corpus.samples.size(), 0);
  std::string current;
  int64_t offset = 0;
  for (size_t i = 0; i < corpus.samples.size(); ++i) {
    const Sample& s = corpus.samples[i];
    if (s.utterance != current || s.chunk == 0) {
      current = s.utterance;
      offset = 0;
    }
    starts[i] = offset;
    offset += s.num_frames();
  }
  return starts;
}

ChunkAudio load_chunk_audio(const PreparedCorpus& corpus, const DataConfig& data,
                            const std::vector<Split>& splits, int64_t tolerance_frames) {
  ChunkAudio out;
  out.sample_rate = kSpeechSampleRate;
  out.samples.resize(corpus.samples.size());
  const std::set<Split> wanted(splits.begin(), splits.end());
  // Utterances of the wanted splits: their samples, in order, and their total frames.
  std::map<std::string, std::vector<size_t>> members;
  std::vector<std::string> order;
  for (size_t i = 0; i < corpus.samples.size(); ++i) {
    if (!wanted.count(corpus.splits[i])) continue;
    const std::string& u = corpus.samples[i].utterance;
    if (!members.count(u)) order.push_back(u);
    members[u].push_back(i);
  }
  if (order.empty()) return out;
  const CorpusIndex index = index_corpus(data);
  std::map<std::string, const UtteranceFiles*> files;
  for (const auto& u : index.utterances) files[u.id] = &u;
  const std::vector<int64_t> starts = chunk_start_frames(corpus);
  const int fps = corpus.fps;
  std::map<std::string, int64_t> utterance_frames;  // every chunk counts (the take's full length)
  for (size_t i = 0; i < corpus.samples.size(); ++i) {
    int64_t& f = utterance_frames[corpus.samples[i].utterance];
    f = std::max(f, starts[i] + corpus.samples[i].num_frames());
  }
  std::vector<std::string> mismatches;
  for (const std::string& id : order) {
    if (id.find('#') != std::string::npos) {
      out.missing.push_back(
          {id, "a segment of a take split at a tracking gap (its audio offset is unknown)"});
      continue;
    }
    auto it = files.find(id);
    const std::string path = it == files.end() ? "" : utterance_audio_file(index, *it->second);
    if (path.empty()) {
      out.missing.push_back({it == files.end() ? id : it->second->motion,
                             "no audio file (.wav, .flac or the take's .mov) for utterance " + id});
      continue;
    }
    SpeechAudio a;
    try {
      a = load_speech(path, kSpeechSampleRate, true);
    } catch (const NoAudioStream& e) {  // a take recorded without sound
      out.missing.push_back({path, e.what()});
      continue;
    }
    if (a.mixed_down || a.resampled) out.conversions.push_back(a.describe());
    const int64_t frames = utterance_frames[id];
    const double audio_frames = a.seconds() * fps;
    if (std::abs(audio_frames - static_cast<double>(frames)) > static_cast<double>(tolerance_frames)) {
      char buf[256];
      std::snprintf(buf, sizeof buf,
                    "%s: the audio lasts %.3f s (%.1f frames at %d fps) but the motion has %lld frames",
                    id.c_str(), a.seconds(), audio_frames, fps, static_cast<long long>(frames));
      mismatches.push_back(std::string(buf) + " (" + path + ")");
      continue;
    }
    ++out.utterances;
    const double per_frame = static_cast<double>(kSpeechSampleRate) / fps;
    const int64_t total = a.samples.size(0);
    for (size_t i : members[id]) {
      const int64_t s0 = std::llround(static_cast<double>(starts[i]) * per_frame);
      const int64_t s1 =
          std::llround(static_cast<double>(starts[i] + corpus.samples[i].num_frames()) * per_frame);
      torch::Tensor chunk = torch::zeros({s1 - s0}, torch::kFloat32);
      const int64_t have = std::max<int64_t>(0, std::min(s1, total) - s0);
      if (have > 0) chunk.narrow(0, 0, have).copy_(a.samples.narrow(0, s0, have));
      out.samples[i] = chunk;
    }
  }
  if (!mismatches.empty()) {
    std::string msg =
        std::to_string(mismatches.size()) +
        " utterance(s) whose audio disagrees with the motion by more than data.frame_tolerance = " +
        std::to_string(tolerance_frames) + " frames: ";
    for (size_t i = 0; i < mismatches.size(); ++i) msg += (i ? "; " : "") + mismatches[i];
    throw DataError(msg);
  }
  return out;
}

}  // namespace phonemenet
