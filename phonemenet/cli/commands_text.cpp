// `phonemenet g2p TEXT [--json] [--rate R] [--fps N]`: words, ARPAbet phones with stress,
// durations in seconds and frames.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <memory>

#include "phonemenet/cli/cli.h"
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
}

}  // namespace phonemenet::cli
