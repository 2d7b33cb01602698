// `phonemenet g2p TEXT [--json] [--rate R] [--fps N]`: words, ARPAbet phones with stress,
// durations in seconds and frames.
// `phonemenet align --audio A.wav --text T.txt --out A.TextGrid [--voices V,..] [--max-cost C]
//  [--max-disagreement S]`: a
// words/phones TextGrid in MFA's layout (text/align.h), a JSON summary on stdout.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <memory>

#include "phonemenet/cli/cli.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/text/align.h"
#include "phonemenet/text/g2p.h"

namespace phonemenet::cli {

namespace commands_text_detail {

struct G2pArgs {
  std::string text;
  bool json = false;
  G2pOptions options;
};

nlohmann::json g2p_json(const std::string& text, const G2pOptions& o, const G2pResult& r) {
  nlohmann::json words = nlohmann::json::array();
  for (const auto& w : r.words) {
    words.push_back({{"text", w.text},
                     {"token", w.token},
                     {"start", w.start},
                     {"end", w.end},
                     {"first_phone", w.first_phone},
                     {"num_phones", w.num_phones}});
  }
  nlohmann::json phones = nlohmann::json::array();
  int64_t total_frames = 0;
  for (size_t i = 0; i < r.phones.size(); ++i) {
    const auto& p = r.phones[i];
    total_frames += r.frames[i];
    phones.push_back({{"phone", p.phone},
                      {"start", p.start},
                      {"end", p.end},
                      {"seconds", p.end - p.start},
                      {"frames", r.frames[i]},
                      {"word", p.word}});
  }
  return {{"text", text},
          {"speaking_rate", o.speaking_rate},
          {"fps", r.fps},
          {"total_seconds", r.total_seconds},
          {"total_frames", total_frames},
          {"words", words},
          {"phones", phones}};
}

std::string g2p_table(const G2pResult& r) {
  std::string out;
  char line[256];
  int64_t total_frames = 0;
  for (auto f : r.frames) total_frames += f;
  std::snprintf(line, sizeof line, "# %zu words, %zu phones, %.3f s, %lld frames at %d fps\n", r.words.size(),
                r.phones.size(), r.total_seconds, static_cast<long long>(total_frames), r.fps);
  out += line;
  std::snprintf(line, sizeof line, "%-14s %-6s %8s %8s %8s %6s\n", "word", "phone", "start", "end", "seconds",
                "frames");
  out += line;
  for (size_t i = 0; i < r.phones.size(); ++i) {
    const auto& p = r.phones[i];
    std::string word = "-";
    if (p.word >= 0) {
      const auto& w = r.words[static_cast<size_t>(p.word)];
      word = static_cast<int>(i) == w.first_phone ? w.text : "";
    }
    std::snprintf(line, sizeof line, "%-14s %-6s %8.3f %8.3f %8.3f %6lld\n", word.c_str(), p.phone.c_str(),
                  p.start, p.end, p.end - p.start, static_cast<long long>(r.frames[i]));
    out += line;
  }
  return out;
}

struct AlignArgs {
  std::string audio, text_file, transcript, out, voices;
  AlignOptions options;
};

int run_align(const AlignArgs& a) {
  if (a.text_file.empty() == a.transcript.empty()) {
    throw ConfigError("align: give the transcript as --text FILE or --transcript TEXT (one of them)");
  }
  const std::string name = a.text_file.empty() ? "--transcript" : a.text_file;
  const std::string text =
      a.text_file.empty() ? a.transcript : text_as_utf8(read_file_bytes(a.text_file), a.text_file);
  if (trim(text).empty()) throw DataError(name + ": the transcript is empty");
  AlignOptions o = a.options;
  if (!a.voices.empty()) o.voices = split(a.voices, ',');
  check_output_path(a.out, "align --out");  // before the work: a folder or block device is refused now
  const SpeechAudio audio = load_speech(a.audio, kSpeechSampleRate, /*normalize=*/false);
  const ForcedAlignment al = align_transcript(audio.samples, text, o, a.audio);
  write_output(a.out,
               encode_textgrid(timing_textgrid(al.timing)));  // complete or absent; a FIFO is written into
  nlohmann::json j = {{"audio", a.audio},
                      {"textgrid", a.out},
                      {"seconds", al.timing.total_seconds},
                      {"words", al.timing.words.size()},
                      {"phones", al.timing.phones.size()},
                      {"cost", al.cost},
                      {"max_cost", o.max_cost},
                      {"disagreement", al.disagreement},
                      {"voices", al.voices},
                      {"voice_costs", al.voice_costs},
                      {"speech_seconds", al.speech_seconds},
                      {"peak_dbfs", al.peak_dbfs}};
  if (!audio.describe().empty()) j["converted"] = audio.describe();
  std::cout << j.dump() << "\n";
  return 0;
}

}  // namespace commands_text_detail

void add_text_commands(CLI::App& app, Context& ctx) {
  auto args = std::make_shared<commands_text_detail::G2pArgs>();
  CLI::App* g2p = app.add_subcommand("g2p", "Text to ARPAbet phones with stress and durations");
  g2p->add_option("text", args->text, "English text (UTF-8)")->required();
  g2p->add_flag("--json", args->json, "Print one JSON object instead of a table");
  g2p->add_option("--rate", args->options.speaking_rate, "Speaking rate (>1 faster)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  g2p->add_option("--fps", args->options.fps, "Frame rate of the frame counts")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  g2p->add_flag("!--no-pauses", args->options.pauses_at_punctuation,
                "Drop the pauses flite inserts at punctuation");
  g2p->add_flag("!--no-edge-silences", args->options.edge_silences, "Drop the leading and trailing silence");
  g2p->callback([&ctx, args] {
    ctx.action = [args] {
      const G2pResult r = text_to_phones(args->text, args->options);
      if (args->json) {
        std::cout << commands_text_detail::g2p_json(args->text, args->options, r).dump() << "\n";
      } else {
        std::cout << commands_text_detail::g2p_table(r);
      }
      std::cout.flush();
      return 0;
    };
  });

  auto al = std::make_shared<commands_text_detail::AlignArgs>();
  CLI::App* align = app.add_subcommand(
      "align", "Forced alignment without MFA: a words/phones TextGrid for a recording and its transcript");
  align->add_option("--audio", al->audio, "The recording (WAV, FLAC, OGG: any file libsndfile reads)")
      ->required();
  align->add_option("--text", al->text_file, "The transcript (UTF-8 text file)");
  align->add_option("--transcript", al->transcript, "The transcript as an argument");
  align->add_option("--out", al->out, "The TextGrid to write (MFA layout: words, phones)")->required();
  align
      ->add_option("--voices", al->voices,
                   "Reference flite voices, comma separated (kal, kal16, awb, rms, slt)")
      ->default_str(join(AlignOptions().voices, ","));
  align->add_option("--max-cost", al->options.max_cost, "Refuse above this alignment cost (0 = never refuse)")
      ->capture_default_str();
  align
      ->add_option("--max-disagreement", al->options.max_disagreement,
                   "Refuse when the voices put the boundaries further apart (seconds, median)")
      ->capture_default_str();
  align->callback([&ctx, al] { ctx.action = [al] { return commands_text_detail::run_align(*al); }; });
}

}  // namespace phonemenet::cli
